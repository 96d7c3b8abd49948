# open box (YOTO paper, Sec. V-A and Table II): a delivery box with four hinged, spring-loaded
# flaps. Four substeps, synchronous (both hands at every keyframe): go close to the two long flaps
# (LR), flick them open (LR), go close to the two short flaps (LR), flick them open (LR).
# 16 keyframes, 8 a pair of flaps (the paper added frames between the far-apart keyframes).
#
# Frames (world/objects/flap_box.py): flap_long_a hinges on the +y top edge, flap_long_b on -y,
# flap_short_a on +x, flap_short_b on -x; the short flaps lie under the long ones. Each flap frame
# sits at the middle of its free edge, x along the hinge, y inward (from the hinge toward the box's
# centre), z up (closed). Every flap is an over-centre toggle: flicked past overcentre_deg (140)
# it swings on and hangs against the wall; short of it, it falls back shut. The hands dip their
# closed fingertips through the gap between the free edges, slide toward the hinge so the edge
# rides up their fingers, go over the hinge and press the flap down outside, past the toggle point.
# Long flaps are W/2 - 2 cm deep (a 4 cm gap for the 2.6 cm of closed fingers). Units: m, deg.
name: open_box
description: >-
  Both hands reach into the gap between the long flaps and flick them open outward, then do the
  same with the two short flaps.
workcell: workcell.yaml
synchronous: true

objects:
  - name: flap_box
    kind: flap_box
    instances:
      - {category: small_delivery_box, size_cm: [30, 22, 15], mass_kg: 0.35, color: [0.72, 0.55, 0.36],
         params: {long_flap_cm: 9, short_flap_cm: 8}}
      - {category: medium_delivery_box, size_cm: [32, 24, 16], mass_kg: 0.45, color: [0.62, 0.46, 0.29],
         params: {long_flap_cm: 10, short_flap_cm: 9}}
      - {category: shoe_delivery_box, size_cm: [28, 20, 12], mass_kg: 0.3, color: [0.82, 0.68, 0.48],
         params: {long_flap_cm: 8, short_flap_cm: 7}}
      - {category: white_mailer_box, size_cm: [34, 22, 14], mass_kg: 0.4, color: [0.92, 0.92, 0.9],
         params: {long_flap_cm: 9, short_flap_cm: 9}}

# 9 positions (paper): 9 positions x 4 instances = 36 rollouts.
placement:
  objects:
    flap_box:
      teach: {xy: [0.02, 0.0], yaw_deg: 0}
      grid:
        - {xy: [-0.01, -0.03]}
        - {xy: [0.02, -0.03]}
        - {xy: [0.05, -0.03]}
        - {xy: [-0.01, 0.0]}
        - {xy: [0.02, 0.0]}
        - {xy: [0.05, 0.0]}
        - {xy: [-0.01, 0.03]}
        - {xy: [0.02, 0.03]}
        - {xy: [0.05, 0.03]}
      valid_area: {x: [-0.03, 0.07], y: [-0.05, 0.05]}

augmentation:
  multiplier: 100
  translation_m: {x: [-0.02, 0.02], y: [-0.02, 0.02]}
  yaw_deg: [-6, 6]

substeps:
  - name: close_to_long_flaps
    arm: LR
    object: flap_box
    end_keyframe: 3
    success:
      type: all
      of:
        - {type: contact, object: flap_box/flap_long_a, arm: L}
        - {type: contact, object: flap_box/flap_long_b, arm: R}
  - name: flick_open_long_flaps
    arm: LR
    object: flap_box
    end_keyframe: 8
    success:
      type: all
      of:
        - {type: joint, object: flap_box, joint: flap_long_a, min: 150}
        - {type: joint, object: flap_box, joint: flap_long_b, min: 150}
  - name: close_to_short_flaps
    arm: LR
    object: flap_box
    end_keyframe: 11
    success:
      type: all
      of:
        - {type: contact, object: flap_box/flap_short_a, arm: L}
        - {type: contact, object: flap_box/flap_short_b, arm: R}
  - name: flick_open_short_flaps
    arm: LR
    object: flap_box
    end_keyframe: 16
    success:
      type: all
      of:
        - {type: joint, object: flap_box, joint: flap_short_a, min: 150}
        - {type: joint, object: flap_box, joint: flap_short_b, min: 150}
        - {type: joint, object: flap_box, joint: flap_long_a, min: 150}
        - {type: joint, object: flap_box, joint: flap_long_b, min: 150}
        - {type: still, object: flap_box, max_translation_m: 0.03, max_rotation_deg: 10}

keyframes: {count: 16}

# Keyposes of the teaching instance (small_delivery_box 30 x 22 x 15 cm, long flaps 9 cm, short
# 8 cm), each hand in the frame of the flap it opens: L the +y and +x flaps, R the -y and -x ones.
# Positions are (along the hinge, inward, up) from the flap's free edge; TCP 4 mm above the edge
# puts the fingertips 1.5 cm below the flap. The hands work the long flaps 4.5 cm either side of
# the box's middle. Jaws point away from each arm's base (L world -y, R world +y).
teaching:
  fps: 20
  hold_s: 0.4
  keyframes:
    # 1 above the gap between the long flaps
    - t: 1.5
      L: {ref: flap_box/flap_long_a, pos: [-0.045, 0.02, 0.1], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, 0.02, 0.1], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 2 dip the fingertips 1.5 cm below the long flaps' free edges
    - t: 2.8
      L: {ref: flap_box/flap_long_a, pos: [-0.045, 0.02, 0.004], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, 0.02, 0.004], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 3 slide under the free edge toward the hinge: the flap rides up
    - t: 3.8
      L: {ref: flap_box/flap_long_a, pos: [-0.045, -0.01, 0.004], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, -0.01, 0.004], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 4 flick: the flap at ~70 deg
    - t: 5.0
      L: {ref: flap_box/flap_long_a, pos: [-0.045, -0.045, 0.03], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, -0.045, 0.03], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 5 flick: the flap near vertical
    - t: 6.2
      L: {ref: flap_box/flap_long_a, pos: [-0.045, -0.075, 0.06], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, -0.075, 0.06], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 6 over the hinge, pushing the flap past vertical
    - t: 7.6
      L: {ref: flap_box/flap_long_a, pos: [-0.045, -0.11, 0.12], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, -0.11, 0.12], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 7 press it down outside past the over-centre angle (~145 deg)
    - t: 9.0
      L: {ref: flap_box/flap_long_a, pos: [-0.045, -0.139, 0.054], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, -0.139, 0.054], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 8 retreat up; the flap swings down against the wall
    - t: 10.4
      L: {ref: flap_box/flap_long_a, pos: [-0.045, -0.14, 0.16], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
      R: {ref: flap_box/flap_long_b, pos: [-0.045, -0.14, 0.16], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}
    # 9 above the gap between the short flaps
    - t: 12.0
      L: {ref: flap_box/flap_short_a, pos: [0, 0.02, 0.1], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, 0.02, 0.1], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 10 dip the fingertips 1.5 cm below the short flaps' free edges
    - t: 13.3
      L: {ref: flap_box/flap_short_a, pos: [0, 0.02, 0.004], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, 0.02, 0.004], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 11 slide under the free edge toward the hinge
    - t: 14.3
      L: {ref: flap_box/flap_short_a, pos: [0, -0.01, 0.004], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, -0.01, 0.004], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 12 flick: the flap at ~70 deg
    - t: 15.5
      L: {ref: flap_box/flap_short_a, pos: [0, -0.04, 0.03], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, -0.04, 0.03], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 13 flick: the flap near vertical
    - t: 16.7
      L: {ref: flap_box/flap_short_a, pos: [0, -0.065, 0.06], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, -0.065, 0.06], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 14 over the hinge, pushing the flap past vertical
    - t: 18.1
      L: {ref: flap_box/flap_short_a, pos: [0, -0.1, 0.11], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, -0.1, 0.11], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 15 press it down outside past the over-centre angle
    - t: 19.5
      L: {ref: flap_box/flap_short_a, pos: [0, -0.121, 0.049], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, -0.121, 0.049], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
    # 16 retreat up
    - t: 21.0
      L: {ref: flap_box/flap_short_a, pos: [0, -0.12, 0.15], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}
      R: {ref: flap_box/flap_short_b, pos: [0, -0.12, 0.15], approach: [0, 0, -1], jaw: [-1, 0, 0], grip: closed}

evaluation:
  trials_per_combination: 5   # 5 per box: 5 x 4 = 20 trials (paper)
  seed: 0

training:
  seed: 0
  profiles:
    quick: {epochs: 3, batch_size: 16, augmentation_multiplier: 5, num_points: 256, max_rollouts: 4,
            eval_trials_per_combination: 1}
    paper: {epochs: 1000, batch_size: 64, augmentation_multiplier: 100, num_points: 1024}

schedule: {cron: "0 2 * * 5", timezone: UTC}
