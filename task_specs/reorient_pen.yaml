# reorient pen (YOTO paper, appendix "Rollouts of two new tasks"): pick up two pens lying in
# different directions and put them upright into a cup. Strictly asynchronous: the left hand
# picks its pen, turns it upright and drops it into the cup, then the right hand does the same
# with the other pen. 12 keyframes, six substeps.
#
# Frames (world/objects/pen_cup.py): a pen lies along its body's x, its axis d/2 above the table;
# "cup/mouth" is the centre of the cup's rim. Each hand grasps its pen from above 4.5 cm from the
# middle toward the pen's +x end, jaws across the pen; turning the hand 90 deg about the jaw axis
# then holds the pen upright, +x end up, with its other end 4.5 cm + half a length below the TCP.
# Units: metres, degrees.
name: reorient_pen
description: >-
  Left hand picks up a pen lying along x, turns it upright over the cup and drops it in; the right
  hand picks up a second pen lying at 60 deg and does the same.
workcell: workcell.yaml
synchronous: false

objects:
  - name: pen_l
    kind: pen
    instances:
      - {category: marker_pen, size_cm: [14, 1.6], mass_kg: 0.015, color: [0.1, 0.1, 0.12]}
      - {category: highlighter, size_cm: [12.5, 1.8], mass_kg: 0.012, color: [0.95, 0.9, 0.2]}
  - name: pen_r
    kind: pen
    instances:
      - {category: whiteboard_marker, size_cm: [13.5, 1.7], mass_kg: 0.016, color: [0.15, 0.3, 0.85]}
      - {category: jumbo_pencil, size_cm: [15, 1.2], mass_kg: 0.01, color: [0.9, 0.55, 0.15]}
  - name: cup
    kind: cup
    instances:
      - {category: ceramic_pen_cup, size_cm: [10, 8], mass_kg: 0.25, color: [0.35, 0.36, 0.4]}

# 3 positions per pen, the cup in one place: 3 x 3 x 1 positions x 2 x 2 x 1 instances = 36.
placement:
  objects:
    pen_l:
      teach: {xy: [-0.06, 0.16], yaw_deg: 0}
      grid:
        - {xy: [-0.06, 0.16], yaw_deg: 0}
        - {xy: [-0.02, 0.18], yaw_deg: 15}
        - {xy: [-0.10, 0.14], yaw_deg: -15}
      valid_area: {x: [-0.13, 0.01], y: [0.11, 0.21]}
    pen_r:
      teach: {xy: [-0.06, -0.16], yaw_deg: 60}
      grid:
        - {xy: [-0.06, -0.16], yaw_deg: 60}
        - {xy: [-0.02, -0.18], yaw_deg: 45}
        - {xy: [-0.10, -0.14], yaw_deg: 75}
      valid_area: {x: [-0.13, 0.01], y: [-0.21, -0.11]}
    cup:
      teach: {xy: [0.06, 0.0], yaw_deg: 0}
      grid:
        - {xy: [0.06, 0.0], yaw_deg: 0}
      valid_area: {x: [0.03, 0.09], y: [-0.03, 0.03]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-15, 15]

substeps:
  - name: pick_pen_l
    arm: L
    object: pen_l
    end_keyframe: 3
    success:
      type: all
      of:
        - {type: grasped, object: pen_l, arm: L}
        - {type: lifted, object: pen_l, min_height_m: 0.05}
  - name: reorient_pen_l
    arm: L
    object: pen_l
    end_keyframe: 4
    success: {type: orientation, object: pen_l, axis: [1, 0, 0], target: [0, 0, 1], tolerance_deg: 20}
  - name: place_pen_l
    arm: L
    object: pen_l
    end_keyframe: 6
    success:
      type: all
      of:
        - {type: in_region, object: pen_l, ref: cup, min: [-0.05, -0.05, 0.0], max: [0.05, 0.05, 0.12]}
        - {type: orientation, object: pen_l, axis: [1, 0, 0], target: [0, 0, 1], tolerance_deg: 40}
        - {type: not, of: {type: grasped, object: pen_l, arm: L}}
  - name: pick_pen_r
    arm: R
    object: pen_r
    end_keyframe: 9
    success:
      type: all
      of:
        - {type: grasped, object: pen_r, arm: R}
        - {type: lifted, object: pen_r, min_height_m: 0.05}
  - name: reorient_pen_r
    arm: R
    object: pen_r
    end_keyframe: 10
    success: {type: orientation, object: pen_r, axis: [1, 0, 0], target: [0, 0, 1], tolerance_deg: 20}
  - name: place_pen_r
    arm: R
    object: pen_r
    end_keyframe: 12
    success:
      type: all
      of:
        - {type: in_region, object: pen_r, ref: cup, min: [-0.05, -0.05, 0.0], max: [0.05, 0.05, 0.12]}
        - {type: orientation, object: pen_r, axis: [1, 0, 0], target: [0, 0, 1], tolerance_deg: 40}
        - {type: not, of: {type: grasped, object: pen_r, arm: R}}
        - {type: in_region, object: pen_l, ref: cup, min: [-0.05, -0.05, 0.0], max: [0.05, 0.05, 0.12]}

keyframes: {count: 12}

# Keyposes of the teaching instances (marker_pen 14 x 1.6, whiteboard_marker 13.5 x 1.7, cup
# 10 x 8). Grasp: TCP 2.1 cm above the table (fingertips 1 mm above it), so the pen's axis runs
# 2.1 cm - d/2 (~1.3 cm) ahead of the TCP along the approach once upright. Upright, both hands
# point horizontally away from the camera, turned 20 deg toward +y (approach [0.94, 0.34, 0]);
# jaw x approach = up puts each pen's +x end up. The pens stand 1.5 cm either side of the cup's
# axis along x: the left one on the far side, the right one on the near side, so the right hand's
# fingertips stop 1.5 cm short of the first pen and its jaws, opening across x, open beside its
# own pen, not toward the first one (jaws opening toward it knock it over). The hands let go with
# the gripper body 1 cm above the rim (pen's lower end 1.5-2.5 cm above the cup floor); the left
# hand then parks high over its own side. (The 20 deg turn keeps the left wrist off its joint
# limit on the way down; straight +x puts wrist 2 at 175 deg, the limit.)
teaching:
  fps: 20
  hold_s: 0.5
  keyframes:
    # 1 L above the pen, over the grasp point
    - {t: 1.5, L: {ref: pen_l, pos: [0.045, 0, 0.12], approach: [0, 0, -1], jaw: [0, -1, 0], grip: open}}
    # 2 L grasp it across
    - {t: 3.0, L: {ref: pen_l, pos: [0.045, 0, 0.021], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}}
    # 3 L lift it 10 cm
    - {t: 4.5, L: {ref: pen_l, pos: [0.045, 0, 0.12], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}}
    # 4 L upright above the far half of the cup, the pen's lower end ~3 cm above the rim
    - {t: 6.5, L: {ref: cup/mouth, pos: [0.0028, -0.0044, 0.15], approach: [0.94, 0.34, 0], jaw: [0.34, -0.94, 0],
                   grip: closed}}
    # 5 L lower it into the cup and let go
    - {t: 8.0, L: {ref: cup/mouth, pos: [0.0028, -0.0044, 0.04], approach: [0.94, 0.34, 0], jaw: [0.34, -0.94, 0],
                   grip: open}}
    # 6 L park high over its own side, out of the right hand's way
    - {t: 10.0, L: {ref: cup/mouth, pos: [-0.05, 0.20, 0.12], approach: [0, 0, -1], jaw: [1, 0, 0], grip: open}}
    # 7 R above the other pen
    - {t: 12.0, R: {ref: pen_r, pos: [0.045, 0, 0.12], approach: [0, 0, -1], jaw: [0, 1, 0], grip: open}}
    # 8 R grasp it across
    - {t: 13.5, R: {ref: pen_r, pos: [0.045, 0, 0.021], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}}
    # 9 R lift it 10 cm
    - {t: 15.0, R: {ref: pen_r, pos: [0.045, 0, 0.12], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}}
    # 10 R upright above the near half of the cup
    - {t: 17.0, R: {ref: cup/mouth, pos: [-0.0272, -0.0044, 0.15], approach: [0.94, 0.34, 0], jaw: [-0.34, 0.94, 0],
                    grip: closed}}
    # 11 R lower it into the cup in front of the first pen and let go
    - {t: 18.5, R: {ref: cup/mouth, pos: [-0.0272, -0.0044, 0.04], approach: [0.94, 0.34, 0], jaw: [-0.34, 0.94, 0],
                    grip: open}}
    # 12 R back off toward the camera and its own side
    - {t: 20.0, R: {ref: cup/mouth, pos: [-0.14, -0.08, 0.12], approach: [0.94, 0.34, 0], jaw: [-0.34, 0.94, 0],
                    grip: open}}

evaluation:
  trials_per_combination: 3   # 3 per (pen, pen, cup) combination: 3 x 2 x 2 x 1 = 12 trials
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

schedule: {cron: "0 2 * * 6", timezone: UTC}
