# pour water (YOTO paper, Sec. V-A and Table II): a capless bottle with water and an empty mug.
# Six substeps, strictly asynchronous: pick up the mug (R), pick up the bottle (L), bring the mug
# close to the bottle (R), pour the water into the mug (L), put down the bottle (L), put down the
# mug (R). 11 keyframes.
#
# Frames (world/objects/mug.py, bottles.py): the mug's handle is on its body's +x, "mug/handle"
# the centre of the handle's outer bar, pinched with the jaws opening along the body's y while
# approaching along its -x; "mug/mouth" and "water_bottle/mouth" are the rims' centres. The mug
# stands at yaw 180 deg so its handle faces the camera (world -x): both hands come from the
# teacher's side, pointing +x (a horizontal approach toward an arm's own base is out of reach).
# Units: metres, degrees.
name: pour_water
description: >-
  Right hand lifts the mug by its handle, left hand lifts the water bottle; the right hand holds
  the mug beside the bottle, the left hand tilts the bottle 110 deg and pours, then both put their
  objects down.
workcell: workcell.yaml
synchronous: false

objects:
  - name: water_bottle
    kind: water_bottle
    instances:
      - {category: mineral_water, size_cm: [20, 6.5], mass_kg: 0.04, color: [0.72, 0.88, 0.98]}
      - {category: sports_drink, size_cm: [21, 6.8], mass_kg: 0.05, color: [0.2, 0.5, 0.95],
         params: {mouth_diameter_cm: 2.8}}
      - {category: juice_bottle, size_cm: [18, 6.6], mass_kg: 0.06, color: [1.0, 0.6, 0.15],
         params: {mouth_diameter_cm: 3.2}}
      - {category: cola_bottle, size_cm: [22, 6.4], mass_kg: 0.05, color: [0.55, 0.1, 0.1]}
      - {category: green_tea_bottle, size_cm: [19.5, 6.6], mass_kg: 0.05, color: [0.35, 0.7, 0.3]}
      - {category: milk_tea_bottle, size_cm: [17, 7], mass_kg: 0.06, color: [0.85, 0.75, 0.6],
         params: {mouth_diameter_cm: 3.0}}
  - name: mug
    kind: mug
    instances:
      - {category: ceramic_mug, size_cm: [9.5, 8.2], mass_kg: 0.32, color: [0.93, 0.9, 0.84]}
      - {category: glass_mug, size_cm: [10, 7.8], mass_kg: 0.28, color: [0.7, 0.82, 0.86],
         params: {handle_size_cm: 3.5}}
      - {category: enamel_mug, size_cm: [8.5, 8.6], mass_kg: 0.2, color: [0.2, 0.35, 0.7]}

# 3 positions per object (paper): 3 x 3 positions x 6 x 3 instances = 162 rollouts.
placement:
  objects:
    water_bottle:
      teach: {xy: [0.02, 0.16], yaw_deg: 0}
      grid:
        - {xy: [0.02, 0.16], yaw_deg: 0}
        - {xy: [0.06, 0.17], yaw_deg: 0}
        - {xy: [-0.02, 0.15], yaw_deg: 0}
      valid_area: {x: [-0.04, 0.08], y: [0.12, 0.20]}
    mug:
      teach: {xy: [0.10, -0.12], yaw_deg: 180}
      grid:
        - {xy: [0.10, -0.12], yaw_deg: 180}
        - {xy: [0.14, -0.12], yaw_deg: 180}
        - {xy: [0.06, -0.11], yaw_deg: 180}
      valid_area: {x: [0.04, 0.16], y: [-0.16, -0.08]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-10, 10]

substeps:
  - name: pick_mug
    arm: R
    object: mug
    end_keyframe: 3
    success:
      type: all
      of:
        - {type: grasped, object: mug, arm: R}
        - {type: lifted, object: mug, min_height_m: 0.04}
  - name: pick_bottle
    arm: L
    object: water_bottle
    end_keyframe: 6
    success:
      type: all
      of:
        - {type: grasped, object: water_bottle, arm: L}
        - {type: lifted, object: water_bottle, min_height_m: 0.04}
  - name: bring_mug_to_bottle
    arm: R
    object: mug
    end_keyframe: 7
    success:
      type: all
      of:
        - {type: near, object: mug, to: water_bottle, max_distance_m: 0.19, axes: xy}
        - {type: grasped, object: mug, arm: R}
        - {type: lifted, object: mug, min_height_m: 0.03}
  - name: pour_water
    arm: L
    object: water_bottle
    end_keyframe: 9
    success: {type: particles_in, object: water_bottle, container: mug, min_fraction: 0.6}
  - name: put_down_bottle
    arm: L
    object: water_bottle
    end_keyframe: 10
    success:
      type: all
      of:
        - {type: not, of: {type: grasped, object: water_bottle, arm: L}}
        - {type: not, of: {type: lifted, object: water_bottle, min_height_m: 0.01}}
        - {type: orientation, object: water_bottle, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 15}
  - name: put_down_mug
    arm: R
    object: mug
    end_keyframe: 11
    success:
      type: all
      of:
        - {type: not, of: {type: grasped, object: mug, arm: R}}
        - {type: not, of: {type: lifted, object: mug, min_height_m: 0.01}}
        - {type: orientation, object: mug, axis: [0, 0, 1], target: [0, 0, 1], tolerance_deg: 15}
        - {type: particles_in, object: water_bottle, container: mug, min_fraction: 0.5}

keyframes: {count: 11}

# Keyposes of the teaching instances (mineral_water 20 x 6.5, ceramic_mug 9.5 x 8.2: handle bar
# centre 7.5 cm out from the mug's axis at 5 cm height). The right hand pinches the handle bar with
# its approach tilted 20 deg down (a level approach at 4.5-5 cm puts the wrist-2 housing on the
# table for the lower mugs) and keeps that grip to the put-down, so the mug stays upright. The left
# hand grasps the bottle from the camera side 11 cm below the mouth (frame water_bottle/mouth, so
# the mouth-to-grasp lever is the same for every bottle height), jaws across it (jaw -y leaves the
# wrist room to roll). Pouring rolls the wrist 110 deg about the approach (world +x) at a pose given
# in the bottle's footprint frame: the mouth ends at the same place for every bottle, 9.8 cm from
# the footprint toward -y and 23.5 cm up, 8 cm above the ceramic mug's rim. Particles leave only
# past ~105 deg and slide out of the tilted bottle at ~1 m/s, so the jet lands ~7 cm beyond the
# mouth: the mug's axis stands 7.2 cm past the mouth along the pour (17 cm from the bottle's
# footprint, lifted 6 cm), the mouth itself outside the rim. Keyposes after the mug is picked are
# given in the bottle's frame, so the meeting point follows the bottle.
teaching:
  fps: 20
  hold_s: 0.6
  keyframes:
    # 1 R above and in front of the mug handle (7 cm out, 5 cm up)
    - {t: 1.5, R: {ref: mug/handle, pos: [0.07, 0, 0.05], approach: [-0.94, 0, -0.342], jaw: [0, 1, 0], grip: open}}
    # 2 R pinch the handle bar
    - {t: 3.0, R: {ref: mug/handle, pos: [0, 0, 0], approach: [-0.94, 0, -0.342], jaw: [0, 1, 0], grip: closed}}
    # 3 R lift the mug 6 cm
    - {t: 4.5, R: {ref: mug/handle, pos: [0, 0, 0.06], approach: [-0.94, 0, -0.342], jaw: [0, 1, 0], grip: closed}}
    # 4 L in front of the bottle, 10 cm out, 11 cm below its mouth
    - {t: 6.5, L: {ref: water_bottle/mouth, pos: [-0.10, 0, -0.11], approach: [1, 0, 0], jaw: [0, -1, 0], grip: open}}
    # 5 L grasp the bottle across its body
    - {t: 8.0, L: {ref: water_bottle/mouth, pos: [0, 0, -0.11], approach: [1, 0, 0], jaw: [0, -1, 0], grip: closed}}
    # 6 L lift the bottle 6 cm
    - {t: 9.5, L: {ref: water_bottle/mouth, pos: [0, 0, -0.05], approach: [1, 0, 0], jaw: [0, -1, 0], grip: closed}}
    # 7 R bring the mug beside the bottle (mug axis 17 cm toward -y, handle 11 cm up)
    - {t: 12.0, R: {ref: water_bottle, pos: [-0.075, -0.17, 0.11], approach: [0.94, 0, -0.342], jaw: [0, -1, 0],
                    grip: closed}}
    # 8 L raise the bottle and roll it 110 deg toward the mug: pour
    - {t: 14.5, L: {ref: water_bottle, pos: [0, 0.005, 0.2726], approach: [1, 0, 0], jaw: [0, 0.342, -0.9397],
                    grip: closed}}
    # 9 L turn the bottle upright again
    - {t: 17.0, L: {ref: water_bottle/mouth, pos: [0, 0, -0.05], approach: [1, 0, 0], jaw: [0, -1, 0], grip: closed}}
    # 10 L put the bottle down where it stood and let go
    - {t: 18.8, L: {ref: water_bottle/mouth, pos: [0, 0, -0.107], approach: [1, 0, 0], jaw: [0, -1, 0], grip: open}}
    # 11 R put the mug down where it was held and let go (handle heights 4.5-5.3 cm: 3-11 mm drop)
    - {t: 21.0, R: {ref: water_bottle, pos: [-0.075, -0.17, 0.056], approach: [0.94, 0, -0.342], jaw: [0, -1, 0],
                    grip: open}}

evaluation:
  trials_per_combination: 2   # 2 per (bottle, mug) pair: 2 x 6 x 3 = 36 trials (paper)
  seed: 0

training:
  seed: 0
  profiles:
    quick: {epochs: 3, batch_size: 16, augmentation_multiplier: 5, num_points: 256, max_rollouts: 4,
            eval_trials_per_combination: 1}
    paper: {epochs: 500, batch_size: 64, augmentation_multiplier: 100, num_points: 1024}
    # the largest profile this 2-core machine trains for every method in minutes per task; evaluated with
    # the paper's trial counts (evaluation.trials_per_combination; one per combination gave 4-18 trials a
    # task, one trial moving its rate by 6-25 points)
    cpu: {epochs: 40, batch_size: 32, learning_rate: 1.0e-3, augmentation_multiplier: 25, num_points: 512,
          max_rollouts: 24}

schedule: {cron: "0 2 * * 2", timezone: UTC}
