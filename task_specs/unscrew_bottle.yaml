# unscrew bottle (YOTO paper, Sec. V-A and Table II): a capped bottle with water. Five substeps,
# strictly asynchronous: pick up the bottle (L), bring it close to the right arm (L), unscrew the
# cap (R), put the cap down (R), put the bottle down (L). 12 keyframes.
#
# Frames (world/objects/bottles.py): "capped_bottle/cap" is the centre of the cap's top face; the
# cap is its own body, welded to a seat that rides the thread until cap_turn reaches
# free_after_turns turns. Turning counter-clockwise seen from above loosens: with the hand
# pointing down that is a NEGATIVE twist_deg (twist is about the approach). Each stroke turns the
# wrist 170 deg (under 180 deg: the held move interpolates the TCP rotation the short way round,
# so the stroke keeps its direction), which turns the cap ~161 deg (the pads give a little). The
# cap frees after 1.5 turns (540 deg): three strokes bring it to ~482 deg, the fourth frees it
# ~60 deg in. To fit four strokes (4 + 3 regrasps) into the 12 keyframes, neither hand has a
# separate pre-grasp keyframe: the executor's straight final approach (4 cm along the approach)
# brings the open gripper in head-on. Units: metres, degrees.
name: unscrew_bottle
description: >-
  Left hand picks the bottle up and holds it out to the right hand, which unscrews the cap in
  four regrasp strokes, carries the cap away and puts it down; the left hand puts the bottle back.
workcell: workcell.yaml
synchronous: false

objects:
  - name: capped_bottle
    kind: capped_bottle
    instances:
      - {category: mineral_water, size_cm: [21, 6.5], mass_kg: 0.35, color: [0.7, 0.87, 0.97],
         params: {cap_height_cm: 2.0, cap_diameter_cm: 3.2, free_after_turns: 1.5}}
      - {category: sports_drink, size_cm: [22, 6.8], mass_kg: 0.4, color: [0.2, 0.45, 0.9],
         params: {cap_height_cm: 2.2, cap_diameter_cm: 3.6, free_after_turns: 1.5}}
      - {category: soda_bottle, size_cm: [20, 6.2], mass_kg: 0.33, color: [0.3, 0.65, 0.35],
         params: {cap_height_cm: 1.8, cap_diameter_cm: 3.0, free_after_turns: 1.5}}
      - {category: iced_tea, size_cm: [19, 6.6], mass_kg: 0.36, color: [0.75, 0.45, 0.2],
         params: {cap_height_cm: 2.0, cap_diameter_cm: 3.4, free_after_turns: 1.5}}
      - {category: juice_bottle, size_cm: [18, 7], mass_kg: 0.38, color: [0.98, 0.7, 0.15],
         params: {cap_height_cm: 2.2, cap_diameter_cm: 3.8, free_after_turns: 1.5}}
      - {category: vitamin_water, size_cm: [21.5, 6.4], mass_kg: 0.34, color: [0.8, 0.35, 0.6],
         params: {cap_height_cm: 2.0, cap_diameter_cm: 3.3, free_after_turns: 1.5}}

# 9 positions (paper): 9 positions x 6 instances = 54 rollouts.
placement:
  objects:
    capped_bottle:
      teach: {xy: [0.0, 0.16], yaw_deg: 0}
      grid:
        - {xy: [-0.03, 0.13]}
        - {xy: [0.0, 0.13]}
        - {xy: [0.03, 0.13]}
        - {xy: [-0.03, 0.16]}
        - {xy: [0.0, 0.16]}
        - {xy: [0.03, 0.16]}
        - {xy: [-0.03, 0.19]}
        - {xy: [0.0, 0.19]}
        - {xy: [0.03, 0.19]}
      valid_area: {x: [-0.05, 0.05], y: [0.11, 0.21]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-30, 30]   # a bottle is round: yaw only turns the keyposes with it

substeps:
  - name: pick_bottle
    arm: L
    object: capped_bottle
    end_keyframe: 1
    success: {type: grasped, object: capped_bottle, arm: L}
  - name: bring_bottle_to_right_arm
    arm: L
    object: capped_bottle
    end_keyframe: 2
    success:
      type: all
      of:
        - {type: grasped, object: capped_bottle, arm: L}
        - {type: lifted, object: capped_bottle, min_height_m: 0.04}
        - {type: in_region, object: capped_bottle, ref: world, min: [-0.15, -0.08, 0.03], max: [0.15, 0.09, 0.2]}
  - name: unscrew_cap
    arm: R
    object: capped_bottle
    end_keyframe: 10
    success:
      type: all
      of:
        - {type: joint, object: capped_bottle, joint: cap_turn, min: 540}
        - {type: grasped, object: capped_bottle/cap, arm: R}
  - name: put_down_cap
    arm: R
    object: capped_bottle
    end_keyframe: 11
    success:
      type: all
      of:
        - {type: not, of: {type: grasped, object: capped_bottle/cap, arm: R}}
        - {type: not, of: {type: near, object: capped_bottle/cap, to: capped_bottle, max_distance_m: 0.15, axes: xy}}
  - name: put_down_bottle
    arm: L
    object: capped_bottle
    end_keyframe: 12
    success:
      type: all
      of:
        - {type: not, of: {type: grasped, object: capped_bottle, arm: L}}
        - {type: not, of: {type: lifted, object: capped_bottle, min_height_m: 0.01}}
        - {type: orientation, object: capped_bottle, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 15}
        - {type: not, of: {type: near, object: capped_bottle/cap, to: capped_bottle, max_distance_m: 0.15, axes: xy}}

keyframes: {count: 12}

# Keyposes of the teaching instance (mineral_water: 21 cm to the cap top, 6.5 cm across, cap
# 2.0 x 3.2 cm). The left hand grasps the bottle from the camera side at 9 cm and holds it out
# 14 cm toward the right arm, 6 cm up; the cap keyposes are relative to the cap's initial frame
# plus that displacement (0, -0.14, 0.06). The right hand pinches the cap from above with the TCP
# 2 mm below the cap top (fingertips 2 mm below the cap's lower edge, beside the neck; jaw along
# world y at twist 0 puts the wrist's last joint near the middle of its range), follows
# the thread's rise (1.4 mm a stroke), lifts the cap 2.5 cm during the fourth stroke (it frees
# early in it) and puts it down 30 cm away, far enough that the straight path clears the bottle's
# shoulder. Held in the air, the bottle turns ~0.3 deg in the left hand per stroke (~1 deg in all).
teaching:
  fps: 20
  hold_s: 0.6
  keyframes:
    # 1 L grasp the bottle across its body, from the camera side
    - {t: 2.0, L: {ref: capped_bottle, pos: [0, 0, 0.09], approach: [1, 0, 0], jaw: [0, 1, 0], grip: closed}}
    # 2 L lift it and hold it out toward the right arm
    - {t: 4.0, L: {ref: capped_bottle, pos: [0, -0.14, 0.15], approach: [1, 0, 0], jaw: [0, 1, 0], grip: closed}}
    # 3 R down onto the cap from above, wrist turned +85 deg, grasp it
    - {t: 6.0, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.058], approach: [0, 0, -1], jaw: [0, 1, 0], twist_deg: 85,
                   grip: closed}}
    # 4 R stroke 1: turn -170 deg (counter-clockwise from above), open at the end
    - {t: 8.0, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.0594], approach: [0, 0, -1], jaw: [0, 1, 0],
                   twist_deg: -85, grip: open}}
    # 5 R turn back open, regrasp
    - {t: 9.5, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.0594], approach: [0, 0, -1], jaw: [0, 1, 0],
                    twist_deg: 85, grip: closed}}
    # 6 R stroke 2, open at the end
    - {t: 11.5, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.0608], approach: [0, 0, -1], jaw: [0, 1, 0],
                    twist_deg: -85, grip: open}}
    # 7 R turn back open, regrasp
    - {t: 13.0, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.0608], approach: [0, 0, -1], jaw: [0, 1, 0],
                    twist_deg: 85, grip: closed}}
    # 8 R stroke 3, open at the end
    - {t: 15.0, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.0622], approach: [0, 0, -1], jaw: [0, 1, 0],
                    twist_deg: -85, grip: open}}
    # 9 R turn back open, regrasp
    - {t: 16.5, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.0622], approach: [0, 0, -1], jaw: [0, 1, 0],
                    twist_deg: 85, grip: closed}}
    # 10 R stroke 4 frees the cap; lift it 2.5 cm
    - {t: 18.5, R: {ref: capped_bottle/cap, pos: [0, -0.14, 0.087], approach: [0, 0, -1], jaw: [0, 1, 0],
                    twist_deg: -85, grip: closed}}
    # 11 R put the cap down on the table, 30 cm from where the bottle is held, and let go
    - {t: 21.0, R: {ref: capped_bottle, pos: [0.12, -0.42, 0.021], approach: [0, 0, -1], jaw: [0, 1, 0], twist_deg: -85,
                    grip: open}}
    # 12 L put the bottle back where it stood and let go
    - {t: 23.5, L: {ref: capped_bottle, pos: [0, 0, 0.093], approach: [1, 0, 0], jaw: [0, 1, 0], grip: open}}

evaluation:
  trials_per_combination: 5   # 5 per bottle: 5 x 6 = 30 trials (paper)
  seed: 0

training:
  seed: 0
  # BiDP's frame turns with the bottle's cloud here: the augmentation turns the round bottle about its
  # axis and its keyposes with it, a yaw the workcell frame cannot see in a round cloud (plan error on
  # the cpu profile's training episodes 1.2 mm with it, 3.7 mm without; benchmarks/policy_frame.py)
  overrides:
    bidp: {encoder.frame: object}
  profiles:
    quick: {epochs: 3, batch_size: 16, augmentation_multiplier: 5, num_points: 256, max_rollouts: 4,
            eval_trials_per_combination: 1}
    paper: {epochs: 1000, batch_size: 64, augmentation_multiplier: 100, num_points: 1024}
    # the largest profile this 2-core machine trains for every method in minutes per task; evaluated with
    # the paper's trial counts (evaluation.trials_per_combination; one per combination gave 4-18 trials a
    # task, one trial moving its rate by 6-25 points)
    cpu: {epochs: 40, batch_size: 32, learning_rate: 1.0e-3, augmentation_multiplier: 25, num_points: 512,
          max_rollouts: 24}

schedule: {cron: "0 2 * * 3", timezone: UTC}
