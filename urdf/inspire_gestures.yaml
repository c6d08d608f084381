# The 14 coarse GAAF-Dex gestures, defined for the Inspire right hand by this project.
# No public source gives their names or joint angles; the ids are the published ones
# (DESIGN.md §3 lists which task–tool pairs use each). Every joint value is in radians and
# inside the hand's limits: thumb yaw −0.1…1.3 (0 = beside the palm, 1.3 = opposing the
# fingers), thumb pitch 0…0.5 (bend), finger proximal 0…1.7 (0 = straight).
# functional_finger: the finger whose tip goes on the functional part by default.
gestures:
  - id: 0
    name: trigger_press
    description: Middle, ring and little wrap the handle; the index is half bent on the trigger.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 1.0
      R_thumb_proximal_pitch_joint: 0.35
      R_index_proximal_joint: 0.75
      R_middle_proximal_joint: 1.35
      R_ring_proximal_joint: 1.4
      R_pinky_proximal_joint: 1.45
  - id: 1
    name: slim_handle_power_grip
    description: All fingers closed round a slim handle (screwdriver, hammer, spatula), thumb over them.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 1.15
      R_thumb_proximal_pitch_joint: 0.45
      R_index_proximal_joint: 1.3
      R_middle_proximal_joint: 1.35
      R_ring_proximal_joint: 1.4
      R_pinky_proximal_joint: 1.45
  - id: 2
    name: thumb_side_switch
    description: Fingers wrap a flashlight body; the thumb lies along it and presses the side switch.
    functional_finger: thumb
    joints:
      R_thumb_proximal_yaw_joint: 0.3
      R_thumb_proximal_pitch_joint: 0.2
      R_index_proximal_joint: 1.2
      R_middle_proximal_joint: 1.25
      R_ring_proximal_joint: 1.3
      R_pinky_proximal_joint: 1.35
  - id: 3
    name: flat_palm_press
    description: Fingers nearly straight, pressing down on a stapler's top with palm and finger pads.
    functional_finger: middle
    joints:
      R_thumb_proximal_yaw_joint: 0.0
      R_thumb_proximal_pitch_joint: 0.05
      R_index_proximal_joint: 0.25
      R_middle_proximal_joint: 0.2
      R_ring_proximal_joint: 0.2
      R_pinky_proximal_joint: 0.25
  - id: 4
    name: three_finger_pinch
    description: Thumb opposes index and middle to pinch a plug's body and push or pull it.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 1.25
      R_thumb_proximal_pitch_joint: 0.3
      R_index_proximal_joint: 0.85
      R_middle_proximal_joint: 0.9
      R_ring_proximal_joint: 1.5
      R_pinky_proximal_joint: 1.6
  - id: 5
    name: lateral_pinch
    description: The thumb pad clamps against the side of the bent index, as on a knife's blade.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 0.5
      R_thumb_proximal_pitch_joint: 0.35
      R_index_proximal_joint: 1.0
      R_middle_proximal_joint: 1.2
      R_ring_proximal_joint: 1.3
      R_pinky_proximal_joint: 1.35
  - id: 6
    name: wide_cylinder_wrap
    description: Fingers curved round a wide body (bottle, cup, drill), thumb opposed.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 1.05
      R_thumb_proximal_pitch_joint: 0.05
      R_index_proximal_joint: 0.5
      R_middle_proximal_joint: 0.55
      R_ring_proximal_joint: 0.6
      R_pinky_proximal_joint: 0.65
  - id: 7
    name: loop_handle_wrap
    description: Fingers through a loop handle (kettle, flashlight grip), thumb resting on top.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 0.6
      R_thumb_proximal_pitch_joint: 0.25
      R_index_proximal_joint: 1.05
      R_middle_proximal_joint: 1.1
      R_ring_proximal_joint: 1.15
      R_pinky_proximal_joint: 1.2
  - id: 8
    name: lever_hook
    description: Fingers bent into a hook over a door lever, thumb open beside the palm.
    functional_finger: middle
    joints:
      R_thumb_proximal_yaw_joint: -0.1
      R_thumb_proximal_pitch_joint: 0.0
      R_index_proximal_joint: 1.0
      R_middle_proximal_joint: 1.0
      R_ring_proximal_joint: 1.0
      R_pinky_proximal_joint: 1.0
  - id: 9
    name: index_point_press
    description: Index straight and pointing, the others curled; taps a button, key or switch.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 0.9
      R_thumb_proximal_pitch_joint: 0.4
      R_index_proximal_joint: 0.15
      R_middle_proximal_joint: 1.55
      R_ring_proximal_joint: 1.6
      R_pinky_proximal_joint: 1.6
  - id: 10
    name: knife_handle_index_guide
    description: Middle, ring and little wrap the handle; the index lies along the spine, thumb at the side.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 0.7
      R_thumb_proximal_pitch_joint: 0.3
      R_index_proximal_joint: 0.35
      R_middle_proximal_joint: 1.3
      R_ring_proximal_joint: 1.35
      R_pinky_proximal_joint: 1.4
  - id: 11
    name: lid_twist_spread
    description: Fingertips spread round a lid or handwheel with the thumb opposed, ready to twist.
    functional_finger: thumb
    joints:
      R_thumb_proximal_yaw_joint: 1.3
      R_thumb_proximal_pitch_joint: 0.1
      R_index_proximal_joint: 0.45
      R_middle_proximal_joint: 0.45
      R_ring_proximal_joint: 0.45
      R_pinky_proximal_joint: 0.5
  - id: 12
    name: scissor_loops
    description: Thumb in one loop, middle and ring in the other, index steadying the blades.
    functional_finger: thumb
    joints:
      R_thumb_proximal_yaw_joint: 0.8
      R_thumb_proximal_pitch_joint: 0.1
      R_index_proximal_joint: 0.6
      R_middle_proximal_joint: 1.0
      R_ring_proximal_joint: 1.05
      R_pinky_proximal_joint: 1.3
  - id: 13
    name: pliers_squeeze
    description: Fingers and palm squeeze the two handles of pliers together.
    functional_finger: index
    joints:
      R_thumb_proximal_yaw_joint: 1.0
      R_thumb_proximal_pitch_joint: 0.5
      R_index_proximal_joint: 1.15
      R_middle_proximal_joint: 1.2
      R_ring_proximal_joint: 1.25
      R_pinky_proximal_joint: 1.3
