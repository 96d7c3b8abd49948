# flip basket (YOTO paper, appendix "Rollouts of two new tasks"): flip a non-prehensile woven
# basket, resting mouth down, 180 deg so that its mouth faces up. Too wide for either gripper, it
# is held between the two hands: synchronous, both hands at every keyframe. Four substeps: close
# in on the basket's long walls (LR), lift it (LR), turn it over (LR), put it down (LR).
# 12 keyframes.
#
# Frames (world/objects/basket.py): the body frame sits at the centre of the mouth on the table,
# x along the length, y across, z up; the floor is the top plate. "basket/rim" sits at the mouth's
# centre with its z axis out of the mouth (down at first): flipping the basket turns it up.
# "basket/wall_py" / "wall_ny" sit at the centres of the long walls' outer faces (half height),
# axes as the body's. The hands point at each other along the body's y (L at wall_py along -y, R
# at wall_ny along +y: with the basket at yaw 15 deg, L comes from world +y turned 15 deg toward
# the camera, R from -y turned 15 deg away from it, each from its own arm's side), their
# closed fingertips pressing the long walls at half height, jaws horizontal along the body's x
# (the gripper bodies stay clear of the table). Turning the basket about the squeeze axis is a
# roll of both wrists about their approach, opposite ways (L twist -theta, R +theta), in 60 deg
# steps (each under 180 deg, so the IK keeps the direction); the squeeze axis is at half height,
# so the basket sets down mouth up at the same hand height. The basket must stay between both
# hands while it turns (it must not drop and land mouth up by chance). Units: metres, degrees.
name: flip_basket
description: >-
  Both hands squeeze the mouth-down basket's long walls, lift it 11 cm, roll it over 180 deg
  between them and set it down mouth up.
workcell: workcell.yaml
synchronous: true

objects:
  - name: basket
    kind: basket
    instances:
      - {category: wicker_basket, size_cm: [24, 16, 12], mass_kg: 0.2, color: [0.65, 0.48, 0.28]}
      - {category: rattan_basket, size_cm: [26, 17, 12], mass_kg: 0.25, color: [0.5, 0.34, 0.18]}
      - {category: seagrass_basket, size_cm: [22, 16, 11], mass_kg: 0.18, color: [0.74, 0.66, 0.42]}

# 9 positions: 9 positions x 3 instances = 27 rollouts. The basket stands at yaw 15 deg, its length
# nearly along world x, so that the hands squeeze its long walls from either side of the camera's
# view, both in sight. Measured (oracle for every basket, inject of the teaching, the 27 grid
# rollouts; then the synthetic video through perception, inject and replay): at yaw 90 the hands
# came along world x, R behind the basket from the camera (hidden in frames 42-288, 11 of the 12
# keyframes found); at yaw 23 and 30 R is still hidden for most of the video (11-12 keyframes, the
# replay 2/4 at 23); at yaw 15 both hands are tracked (12 of 12 keyframes, the replay 4/4). Nearer
# yaw 0 the arms fold onto themselves (each wrist between its own base and the basket, the gripper
# pointing away from its base at table height): at yaw 0 the injected teaching fails (R's fingers
# hit its upper arm on the first approach), at yaw 10 the oracle fails for the wicker basket (no
# straight-line roll from the IK branch), and 13 of the 27 grid rollouts pass at yaw 7, 10 at yaw 5.
# At yaw 15 every grid position passes for every basket, and 20 of 24 sampled augmented episodes
# (paper profile, yaw 7.5-22.2 deg) re-execute (24 of 24 at yaw 90); 3 of the 4 fail a roll
# without a straight-line move from the IK branch, 1 a collision.
placement:
  objects:
    basket:
      teach: {xy: [0.02, 0.0], yaw_deg: 15}
      grid:
        - {xy: [-0.01, -0.03], yaw_deg: 15}
        - {xy: [0.02, -0.03], yaw_deg: 15}
        - {xy: [0.05, -0.03], yaw_deg: 15}
        - {xy: [-0.01, 0.0], yaw_deg: 15}
        - {xy: [0.02, 0.0], yaw_deg: 15}
        - {xy: [0.05, 0.0], yaw_deg: 15}
        - {xy: [-0.01, 0.03], yaw_deg: 15}
        - {xy: [0.02, 0.03], yaw_deg: 15}
        - {xy: [0.05, 0.03], yaw_deg: 15}
      valid_area: {x: [-0.03, 0.07], y: [-0.05, 0.05]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-8, 8]

substeps:
  - name: close_to_basket
    arm: LR
    object: basket
    end_keyframe: 3
    success:
      type: all
      of:
        - {type: contact, object: basket, arm: L}
        - {type: contact, object: basket, arm: R}
  - name: lift_basket
    arm: LR
    object: basket
    end_keyframe: 5
    success:
      type: all
      of:
        - {type: lifted, object: basket, min_height_m: 0.08}
        - {type: contact, object: basket, arm: L}
        - {type: contact, object: basket, arm: R}
  - name: turn_basket_over
    arm: LR
    object: basket
    end_keyframe: 8
    success:
      type: all
      of:
        - {type: orientation, object: basket/rim, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 25}
        # still in the air: the half-height frame (turning about it does not raise it)
        - {type: lifted, object: basket/wall_py, min_height_m: 0.08}
        - {type: contact, object: basket, arm: L}
        - {type: contact, object: basket, arm: R}
  - name: put_basket_down
    arm: LR
    object: basket
    end_keyframe: 12
    success:
      type: all
      of:
        - {type: orientation, object: basket/rim, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 15}
        - {type: not, of: {type: contact, object: basket, arm: L}}
        - {type: not, of: {type: contact, object: basket, arm: R}}
        - {type: in_region, object: basket/rim, ref: world, min: [-0.45, -0.65, 0.09], max: [0.45, 0.65, 0.14]}

keyframes: {count: 12}

# Keyposes relative to the long walls' frames (wall_py for L, wall_ny for R: the centre of the
# wall's outer face, at half height), so that every instance is squeezed the same way whatever
# its width and height: the TCP 18 mm out from the wall puts the closed fingertips (20 mm past
# the TCP) 2 mm into it. The squeeze axis stays at half height, so the basket turned over about it
# comes down mouth up at the hands' starting height.
teaching:
  fps: 20
  hold_s: 0.5
  keyframes:
    # 1 both hands level with the walls' middle, 6 cm out, fingers closed
    - t: 1.5
      L: {ref: basket/wall_py, pos: [0, 0.06, 0], approach: [0, -1, 0], jaw: [1, 0, 0], grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.06, 0], approach: [0, 1, 0], jaw: [1, 0, 0], grip: closed}
    # 2 fingertips 2 mm from the long walls
    - t: 3.0
      L: {ref: basket/wall_py, pos: [0, 0.022, 0], approach: [0, -1, 0], jaw: [1, 0, 0], grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.022, 0], approach: [0, 1, 0], jaw: [1, 0, 0], grip: closed}
    # 3 squeeze: fingertips 2 mm into each wall (about 11 N each)
    - t: 4.0
      L: {ref: basket/wall_py, pos: [0, 0.018, 0], approach: [0, -1, 0], jaw: [1, 0, 0], grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0], approach: [0, 1, 0], jaw: [1, 0, 0], grip: closed}
    # 4 lift 2 cm
    - t: 5.2
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.02], approach: [0, -1, 0], jaw: [1, 0, 0], grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.02], approach: [0, 1, 0], jaw: [1, 0, 0], grip: closed}
    # 5 lift 11 cm: the basket's corners clear the table as it turns
    - t: 6.6
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.11], approach: [0, -1, 0], jaw: [1, 0, 0], grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.11], approach: [0, 1, 0], jaw: [1, 0, 0], grip: closed}
    # 6 turn the basket 60 deg about the squeeze axis (world x; the wrists roll opposite ways)
    - t: 8.0
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.11], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -60, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.11], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 60, grip: closed}
    # 7 turn 120 deg
    - t: 9.4
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.11], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -120, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.11], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 120, grip: closed}
    # 8 turn 180 deg: mouth up
    - t: 10.8
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.11], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -180, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.11], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 180, grip: closed}
    # 9 lower
    - t: 12.2
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.02], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -180, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.02], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 180, grip: closed}
    # 10 set it down (its floor 1 mm above the table)
    - t: 13.4
      L: {ref: basket/wall_py, pos: [0, 0.018, 0.001], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -180, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.018, 0.001], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 180, grip: closed}
    # 11 let go: both hands move out 4.2 cm
    - t: 14.6
      L: {ref: basket/wall_py, pos: [0, 0.06, 0.001], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -180, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.06, 0.001], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 180, grip: closed}
    # 12 retreat up
    - t: 16.0
      L: {ref: basket/wall_py, pos: [0, 0.06, 0.10], approach: [0, -1, 0], jaw: [1, 0, 0], twist_deg: -180, grip: closed}
      R: {ref: basket/wall_ny, pos: [0, -0.06, 0.10], approach: [0, 1, 0], jaw: [1, 0, 0], twist_deg: 180, grip: closed}

evaluation:
  trials_per_combination: 5   # 5 per basket: 5 x 3 = 15 trials
  seed: 0

training:
  seed: 0
  profiles:
    quick: {epochs: 3, batch_size: 16, augmentation_multiplier: 5, num_points: 256, max_rollouts: 4,
            eval_trials_per_combination: 1}
    paper: {epochs: 1000, batch_size: 64, augmentation_multiplier: 100, num_points: 1024}
    # the largest profile this 2-core machine trains for every method in minutes per task; evaluated with
    # the paper's trial counts (evaluation.trials_per_combination; one per combination gave 4-18 trials a
    # task, one trial moving its rate by 6-25 points)
    cpu: {epochs: 40, batch_size: 32, learning_rate: 1.0e-3, augmentation_multiplier: 25, num_points: 512,
          max_rollouts: 24}

schedule: {cron: "0 2 * * 0", timezone: UTC}
