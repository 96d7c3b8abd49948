# uncover lid (YOTO paper, Sec. V-A and Table II): a rectangular box with a loose top lid and no
# handles. Three substeps, synchronous (both hands at every keyframe): go to the lower middle part
# of the lid (LR), lift the lid (LR), put the lid down to one side (LR). 12 keyframes.
#
# Frames (world/objects/lidded_box.py), axes as the body's (x along the length, y across):
# "lidded_box/skirt_py" / "skirt_ny" sit at the middle of the lower edge of the lid's long skirts'
# outer faces (y = +-W/2), "lidded_box/foot_py" / "foot_ny" on the table right below them. The
# hands squeeze the lid's two long skirts with closed fingers held vertically, jaws along y, so
# the outer face of the closed fingers (13 mm from the TCP) presses 3 mm into each skirt; nothing
# else holds the lid. Each jaw points away from its arm's base (L -y, R +y): the wrists then stay
# in the middle of their range. The box body must stay where it is all along (the paper's failure:
# squeezing too hard or too far apart lifts the whole box), and the lid must come up level and
# held by both hands (the other failure: without coordination it tilts and falls). Units: metres,
# degrees.
#
# The boxes are printed (surface: printed): evenly lit, a flat-coloured top gives stereo nothing
# to match, and the camera saw the red cookie box's near end only.
name: uncover_lid
description: >-
  Both hands come down beside the lid's long sides, squeeze its skirt, lift it 11 cm, carry it
  26 cm along +x and put it down beside the box.
workcell: workcell.yaml
synchronous: true

objects:
  - name: lidded_box
    kind: lidded_box
    instances:
      - {category: shoe_box, size_cm: [24, 15, 10], mass_kg: 0.35, color: [0.85, 0.8, 0.7],
         params: {lid_height_cm: 3.0, lid_mass_kg: 0.08}, surface: printed}
      - {category: cookie_box, size_cm: [22, 16, 9], mass_kg: 0.3, color: [0.8, 0.25, 0.25],
         params: {lid_height_cm: 2.5, lid_mass_kg: 0.07}, surface: printed}
      - {category: gift_box, size_cm: [20, 14, 10], mass_kg: 0.28, color: [0.3, 0.55, 0.8],
         params: {lid_height_cm: 3.5, lid_mass_kg: 0.07}, surface: printed}
      - {category: tea_gift_box, size_cm: [26, 17, 9], mass_kg: 0.4, color: [0.3, 0.5, 0.3],
         params: {lid_height_cm: 3.0, lid_mass_kg: 0.1}, surface: printed}
      - {category: storage_box, size_cm: [25, 18, 12], mass_kg: 0.45, color: [0.6, 0.6, 0.63],
         params: {lid_height_cm: 4.0, lid_mass_kg: 0.12}, surface: printed}
    held_out: [storage_box]

# 9 positions (paper): 9 positions x 5 instances = 45 rollouts.
placement:
  objects:
    lidded_box:
      teach: {xy: [-0.06, 0.0], yaw_deg: 0}
      grid:
        - {xy: [-0.09, -0.03]}
        - {xy: [-0.06, -0.03]}
        - {xy: [-0.03, -0.03]}
        - {xy: [-0.09, 0.0]}
        - {xy: [-0.06, 0.0]}
        - {xy: [-0.03, 0.0]}
        - {xy: [-0.09, 0.03]}
        - {xy: [-0.06, 0.03]}
        - {xy: [-0.03, 0.03]}
      valid_area: {x: [-0.11, -0.01], y: [-0.05, 0.05]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-8, 8]

substeps:
  - name: close_to_lid
    arm: LR
    object: lidded_box
    end_keyframe: 3
    success:
      type: all
      of:
        - {type: contact, object: lidded_box/lid, arm: L}
        - {type: contact, object: lidded_box/lid, arm: R}
        - {type: still, object: lidded_box, max_translation_m: 0.01, max_rotation_deg: 3}
  - name: lift_lid
    arm: LR
    object: lidded_box
    end_keyframe: 6
    success:
      type: all
      of:
        - {type: lifted, object: lidded_box/lid, min_height_m: 0.08}
        - {type: orientation, object: lidded_box/lid, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 10}
        - {type: still, object: lidded_box, max_translation_m: 0.01, max_rotation_deg: 3}
        - {type: contact, object: lidded_box/lid, arm: L}
        - {type: contact, object: lidded_box/lid, arm: R}
  - name: put_lid_aside
    arm: LR
    object: lidded_box
    end_keyframe: 12
    success:
      type: all
      of:
        - {type: in_region, object: lidded_box/lid, ref: lidded_box, min: [0.18, -0.07, 0.0], max: [0.4, 0.07, 0.04]}
        - {type: orientation, object: lidded_box/lid, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 15}
        - {type: not, of: {type: contact, object: lidded_box/lid, arm: L}}
        - {type: not, of: {type: contact, object: lidded_box/lid, arm: R}}
        - {type: still, object: lidded_box, max_translation_m: 0.01, max_rotation_deg: 3}

keyframes: {count: 12}

# Keyposes relative to the lid's skirt frames (skirt_py for L, skirt_ny for R: the middle of the
# long skirt's lower edge, outer face) and, for the set-down, the foot frames on the table right
# below them, so that one teaching holds every instance the same way whatever its width, lid
# height and box height. Grasp: TCP 24 mm above the skirt's lower edge (the fingertips 4 mm above
# it) and 10 mm out from its outer face (the closed fingers' outer faces press 3 mm into it). Set
# down: the TCP 27 mm above the table puts the lid's edge 3 mm above it, 26 cm along +x.
teaching:
  fps: 20
  hold_s: 0.5
  keyframes:
    # 1 both hands above the long sides, 3 cm out, fingers closed
    - t: 1.5
      L: {ref: lidded_box/skirt_py, pos: [0, 0.04, 0.095], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0, -0.04, 0.095], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 2 down beside the skirt
    - t: 3.0
      L: {ref: lidded_box/skirt_py, pos: [0, 0.04, 0.024], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0, -0.04, 0.024], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 3 squeeze the lower part of the skirt from both sides
    - t: 4.2
      L: {ref: lidded_box/skirt_py, pos: [0, 0.01, 0.024], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0, -0.01, 0.024], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 4 break it loose: up 1 cm
    - t: 5.4
      L: {ref: lidded_box/skirt_py, pos: [0, 0.01, 0.034], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0, -0.01, 0.034], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 5 lift
    - t: 6.6
      L: {ref: lidded_box/skirt_py, pos: [0, 0.01, 0.075], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0, -0.01, 0.075], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 6 lift clear of the box: 11 cm up
    - t: 8.0
      L: {ref: lidded_box/skirt_py, pos: [0, 0.01, 0.135], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0, -0.01, 0.135], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 7 carry toward +x
    - t: 9.6
      L: {ref: lidded_box/skirt_py, pos: [0.1, 0.01, 0.145], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0.1, -0.01, 0.145], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 8 above the place beside the box
    - t: 11.2
      L: {ref: lidded_box/skirt_py, pos: [0.26, 0.01, 0.135], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/skirt_ny, pos: [0.26, -0.01, 0.135], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 9 lower: the lid's edge 1 cm above the table
    - t: 12.8
      L: {ref: lidded_box/foot_py, pos: [0.26, 0.01, 0.034], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/foot_ny, pos: [0.26, -0.01, 0.034], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 10 set it down: the edge 3 mm above the table
    - t: 14.0
      L: {ref: lidded_box/foot_py, pos: [0.26, 0.01, 0.027], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/foot_ny, pos: [0.26, -0.01, 0.027], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 11 let go: both hands move out 3 cm
    - t: 15.2
      L: {ref: lidded_box/foot_py, pos: [0.26, 0.04, 0.027], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/foot_ny, pos: [0.26, -0.04, 0.027], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 12 retreat upward
    - t: 16.6
      L: {ref: lidded_box/foot_py, pos: [0.26, 0.04, 0.125], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}
      R: {ref: lidded_box/foot_ny, pos: [0.26, -0.04, 0.125], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}

evaluation:
  trials_per_combination: 5   # 5 per box: 5 x 5 = 25 trials (paper)
  ood_trial_multiplier: 4     # the held-out box, quadrupled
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

schedule: {cron: "0 2 * * 4", timezone: UTC}
