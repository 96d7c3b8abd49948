# pull drawer (YOTO paper, Sec. V-A and Table II): a cabinet with one drawer and a pocketed daily
# object. Six substeps, strictly asynchronous: stabilise the cabinet (L), pull the drawer (R), pick
# the object (L), place it into the drawer (L), stabilise the cabinet again (L), push the drawer
# shut (R). 10 keyframes, motion mask R R L R L L L L L R as the paper's example.
#
# Frames (world/objects/drawer.py): the drawer slides along the cabinet body's +x; the bar handle
# (along the body's y, 24 mm tall) stands 32 mm in front of the +x face at half the cabinet's
# height; "drawer/handle" is the bar's centre, "drawer/inner" the tray floor centre (both move with
# the drawer), "drawer/top" the centre of the cabinet's top face, all with the body's axes. The
# cabinet stands at yaw -90 deg, so its front (+x) faces the right arm (world -y) and the drawer
# opens toward it. The cabinets are 12.5-14 cm tall: the vertically opening jaws that pinch the bar
# reach 53 mm below it, so the bar must stand >= 6 cm above the table.
# Units: metres, degrees; sizes in cm.
name: pull_drawer
description: >-
  Left hand holds the cabinet down while the right hand pulls the drawer open; the left hand puts
  a small boxed object into the drawer and holds the cabinet again while the right hand pushes the
  drawer shut.
workcell: workcell.yaml
synchronous: false

objects:
  - name: drawer
    kind: drawer
    instances:
      - {category: gray_wooden_drawer, size_cm: [26, 20, 13], mass_kg: 1.6, color: [0.55, 0.55, 0.57]}
      - {category: white_plastic_drawer, size_cm: [24, 19, 12.5], mass_kg: 0.9, color: [0.93, 0.93, 0.9]}
      - {category: bamboo_drawer, size_cm: [27, 21, 14], mass_kg: 1.3, color: [0.78, 0.62, 0.38]}
    held_out: [bamboo_drawer]
  - name: item
    kind: box
    instances:
      - {category: vaseline_box, size_cm: [7.5, 6, 4], mass_kg: 0.08, color: [0.2, 0.45, 0.85]}
      - {category: headphone_case, size_cm: [8.5, 6, 3.5], mass_kg: 0.06, color: [0.96, 0.96, 0.96]}
      - {category: soap_box, size_cm: [9, 6, 3.5], mass_kg: 0.12, color: [0.3, 0.75, 0.45]}
      - {category: tea_box, size_cm: [10, 5.5, 5.5], mass_kg: 0.09, color: [0.85, 0.2, 0.2]}
      - {category: card_deck, size_cm: [9, 6.4, 2], mass_kg: 0.1, color: [0.15, 0.15, 0.2]}
      - {category: pocket_tissues, size_cm: [10.5, 5.5, 2.5], mass_kg: 0.03, color: [0.95, 0.85, 0.3]}
      - {category: battery_pack, size_cm: [7, 4.5, 2.5], mass_kg: 0.15, color: [0.95, 0.55, 0.1]}
      - {category: glasses_case, size_cm: [11.5, 5, 4], mass_kg: 0.07, color: [0.45, 0.25, 0.6]}
      - {category: medicine_box, size_cm: [9.5, 5, 3], mass_kg: 0.05, color: [0.55, 0.8, 0.9]}
    held_out: [medicine_box]

# 3 positions per object (paper): 3 x 3 positions x 3 x 9 instances = 243 rollouts.
placement:
  objects:
    drawer:
      teach: {xy: [0.13, 0.13], yaw_deg: -90}
      grid:
        - {xy: [0.13, 0.13], yaw_deg: -90}
        - {xy: [0.16, 0.12], yaw_deg: -90}
        - {xy: [0.10, 0.14], yaw_deg: -90}
      valid_area: {x: [0.08, 0.18], y: [0.10, 0.16]}
    item:  # far enough toward the camera that the carry's straight line clears the cabinet
      teach: {xy: [-0.21, 0.15], yaw_deg: 0}
      grid:
        - {xy: [-0.21, 0.15], yaw_deg: 0}
        - {xy: [-0.18, 0.18], yaw_deg: 0}
        - {xy: [-0.23, 0.12], yaw_deg: 0}
      valid_area: {x: [-0.25, -0.15], y: [0.10, 0.20]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-8, 8]

substeps:
  - name: stabilise_drawer
    arm: L
    object: drawer
    end_keyframe: 3
    success: {type: contact, object: drawer, arm: L}
  - name: pull_drawer
    arm: R
    object: drawer
    end_keyframe: 4
    success:
      type: all
      of:
        - {type: joint, object: drawer, joint: slide, min: 0.10}
        - {type: still, object: drawer, max_translation_m: 0.02, max_rotation_deg: 5}
  - name: pick_object
    arm: L
    object: item
    end_keyframe: 7
    success:
      type: all
      of:
        - {type: grasped, object: item, arm: L}
        - {type: lifted, object: item, min_height_m: 0.08}
  - name: place_object
    arm: L
    object: item
    end_keyframe: 8
    success:
      type: all
      of:
        - {type: in_region, object: item, ref: drawer/inner, min: [-0.10, -0.07, -0.01], max: [0.10, 0.07, 0.06]}
        - {type: not, of: {type: grasped, object: item, arm: L}}
  - name: stabilise_drawer_again
    arm: L
    object: drawer
    end_keyframe: 9
    success: {type: contact, object: drawer, arm: L}
  - name: push_drawer
    arm: R
    object: drawer
    end_keyframe: 10
    success:
      type: all
      of:
        - {type: joint, object: drawer, joint: slide, max: 0.015}
        - {type: in_region, object: item, ref: drawer/inner, min: [-0.10, -0.07, -0.01], max: [0.10, 0.07, 0.06]}
        - {type: still, object: drawer, max_translation_m: 0.03, max_rotation_deg: 8}

keyframes: {count: 10}

# Keyposes of the teaching instances (gray_wooden_drawer 26 x 20 x 13, vaseline_box 7.5 x 6 x 4).
# Drawer frames have the cabinet's axes: +x out of the front (world -y here), z up. The right hand
# pinches the bar with the jaws opening vertically, approaching along the body's -x (the lower
# finger stays 1 cm above the table), and holds it from the grasp to the end; the left hand
# presses the cabinet top with open fingers (fingertips 4 mm below the top: TCP at top + 16 mm)
# and drops the object, its length along the tray's width, from 7.5 cm above the bar's height
# (5-12 mm above the cabinet's top) over the part of the tray pulled out of the cabinet (handle +
# 19 mm along x once the drawer is out 0.13 m); lower, the open fingers stand below the top and
# the way back to the press sweeps them across the cabinet, shoving it. It carries the object 34 cm above the
# bar first: the straight line from the grasp then passes above the cabinet's corner, the object
# >= 4 cm clear of it at the teaching placement (a carry 21 cm up drags the object across the top
# and the cabinet with it). The left jaw points along world -y (away from that arm's base), keeping its
# wrist mid-range.
teaching:
  fps: 20
  hold_s: 0.6
  keyframes:
    # 1 R approach the handle (8 cm in front of the bar)
    - {t: 1.5, R: {ref: drawer/handle, pos: [0.08, 0, 0], approach: [-1, 0, 0], jaw: [0, 0, -1], grip: open}}
    # 2 R grasp the handle
    - {t: 3.0, R: {ref: drawer/handle, pos: [0, 0, 0], approach: [-1, 0, 0], jaw: [0, 0, -1], grip: closed}}
    # 3 L stabilise: press the cabinet top behind the drawer
    - {t: 4.8, L: {ref: drawer/top, pos: [-0.03, 0, 0.016], approach: [0, 0, -1], jaw: [1, 0, 0], grip: open}}
    # 4 R pull the drawer out 0.13 m
    - {t: 6.8, R: {ref: drawer/handle, pos: [0.13, 0, 0], approach: [-1, 0, 0], jaw: [0, 0, -1], grip: closed}}
    # 5 L pre-grasp high above the object (leaving the cabinet top steeply upward)
    - {t: 8.8, L: {ref: item, pos: [0, 0, 0.25], approach: [0, 0, -1], jaw: [0, -1, 0], grip: open}}
    # 6 L grasp across the object's width, fingertips 5 mm above the table
    - {t: 10.3, L: {ref: item, pos: [0, 0, 0.025], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}}
    # 7 L carry it high over the open part of the tray
    - {t: 12.5, L: {ref: drawer/handle, pos: [0.019, 0, 0.34], approach: [0, 0, -1], jaw: [1, 0, 0], grip: closed}}
    # 8 L lower it to just above the cabinet's top and let go
    - {t: 14.3, L: {ref: drawer/handle, pos: [0.019, 0, 0.10], approach: [0, 0, -1], jaw: [1, 0, 0], grip: open}}
    # 9 L stabilise the cabinet again
    - {t: 16.3, L: {ref: drawer/top, pos: [-0.03, 0, 0.016], approach: [0, 0, -1], jaw: [1, 0, 0], grip: open}}
    # 10 R push the drawer shut
    - {t: 18.5, R: {ref: drawer/handle, pos: [-0.003, 0, 0], approach: [-1, 0, 0], jaw: [0, 0, -1], grip: closed}}

evaluation:
  trials_per_combination: 2   # 2 per (drawer, object) pair: 2 x 3 x 9 = 54 trials (paper)
  ood_trial_multiplier: 4     # the held-out pair, quadrupled
  seed: 0

training:
  seed: 0
  # BiDP, the two baselines, the paper's Table III ablations (ids 1-6; id 7 is BiDP) and Fig. 6's scale
  # study (bidp_x5: five transforms per rollout; id 5 is BiDP with none, the profile's multiplier the top)
  methods: [bidp, dp3, equibot, bidp_table3_id1, bidp_table3_id2, bidp_table3_id3, bidp_table3_id4,
            bidp_table3_id5, bidp_table3_id6, bidp_x5]
  profiles:
    quick: {epochs: 3, batch_size: 16, augmentation_multiplier: 5, num_points: 256, max_rollouts: 4,
            eval_trials_per_combination: 1}
    paper: {epochs: 500, batch_size: 64, augmentation_multiplier: 100, num_points: 1024}
    # the largest profile this 2-core machine trains for every method in minutes per task; evaluated with
    # the paper's trial counts (evaluation.trials_per_combination; one per combination gave 4-18 trials a
    # task, one trial moving its rate by 6-25 points)
    cpu: {epochs: 40, batch_size: 32, learning_rate: 1.0e-3, augmentation_multiplier: 25, num_points: 512,
          max_rollouts: 24}

schedule: {cron: "0 2 * * 1", timezone: UTC}
