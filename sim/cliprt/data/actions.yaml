# The 50 predefined natural-language supervisions of CLIP-RT (PAPER.md Fig. 5.3), ids 0-49 in the
# figure's order, each with its end-effector delta (the lookup table of Sec. 5.3.2).
# delta = [dx, dy, dz (m), droll, dpitch, dyaw (deg), gripper]; frame of Fig. 5.4: x away from the viewer,
# y left, z up; rotations clockwise positive ("tilt up" = negative pitch). gripper: 0 close, 1 open,
# null = keep the gripper as it is (every motion action).
actions:
  - {id: 0, text: "move arm back by 20cm", delta: [-0.2, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 1, text: "move arm back by 10cm", delta: [-0.1, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 2, text: "move arm back by 5cm", delta: [-0.05, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 3, text: "move arm back by 1cm", delta: [-0.01, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 4, text: "move arm forward by 1cm", delta: [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 5, text: "move arm forward by 5cm", delta: [0.05, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 6, text: "move arm forward by 10cm", delta: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 7, text: "move arm forward by 20cm", delta: [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 8, text: "move arm to the right by 20cm", delta: [0.0, -0.2, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 9, text: "move arm to the right by 10cm", delta: [0.0, -0.1, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 10, text: "move arm to the right by 5cm", delta: [0.0, -0.05, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 11, text: "move arm to the right by 1cm", delta: [0.0, -0.01, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 12, text: "move arm to the left by 1cm", delta: [0.0, 0.01, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 13, text: "move arm to the left by 5cm", delta: [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 14, text: "move arm to the left by 10cm", delta: [0.0, 0.1, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 15, text: "move arm to the left by 20cm", delta: [0.0, 0.2, 0.0, 0.0, 0.0, 0.0, null]}
  - {id: 16, text: "lower arm by 20cm", delta: [0.0, 0.0, -0.2, 0.0, 0.0, 0.0, null]}
  - {id: 17, text: "lower arm by 10cm", delta: [0.0, 0.0, -0.1, 0.0, 0.0, 0.0, null]}
  - {id: 18, text: "lower arm by 5cm", delta: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0, null]}
  - {id: 19, text: "lower arm by 1cm", delta: [0.0, 0.0, -0.01, 0.0, 0.0, 0.0, null]}
  - {id: 20, text: "raise arm up by 1cm", delta: [0.0, 0.0, 0.01, 0.0, 0.0, 0.0, null]}
  - {id: 21, text: "raise arm up by 5cm", delta: [0.0, 0.0, 0.05, 0.0, 0.0, 0.0, null]}
  - {id: 22, text: "raise arm up by 10cm", delta: [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, null]}
  - {id: 23, text: "raise arm up by 20cm", delta: [0.0, 0.0, 0.2, 0.0, 0.0, 0.0, null]}
  - {id: 24, text: "roll arm 90 degrees counterclockwise", delta: [0.0, 0.0, 0.0, -90.0, 0.0, 0.0, null]}
  - {id: 25, text: "roll arm 45 degrees counterclockwise", delta: [0.0, 0.0, 0.0, -45.0, 0.0, 0.0, null]}
  - {id: 26, text: "roll arm 15 degrees counterclockwise", delta: [0.0, 0.0, 0.0, -15.0, 0.0, 0.0, null]}
  - {id: 27, text: "roll arm 5 degrees counterclockwise", delta: [0.0, 0.0, 0.0, -5.0, 0.0, 0.0, null]}
  - {id: 28, text: "roll arm 5 degrees clockwise", delta: [0.0, 0.0, 0.0, 5.0, 0.0, 0.0, null]}
  - {id: 29, text: "roll arm 15 degrees clockwise", delta: [0.0, 0.0, 0.0, 15.0, 0.0, 0.0, null]}
  - {id: 30, text: "roll arm 45 degrees clockwise", delta: [0.0, 0.0, 0.0, 45.0, 0.0, 0.0, null]}
  - {id: 31, text: "roll arm 90 degrees clockwise", delta: [0.0, 0.0, 0.0, 90.0, 0.0, 0.0, null]}
  - {id: 32, text: "tilt arm up 90 degrees", delta: [0.0, 0.0, 0.0, 0.0, -90.0, 0.0, null]}
  - {id: 33, text: "tilt arm up 45 degrees", delta: [0.0, 0.0, 0.0, 0.0, -45.0, 0.0, null]}
  - {id: 34, text: "tilt arm up 15 degrees", delta: [0.0, 0.0, 0.0, 0.0, -15.0, 0.0, null]}
  - {id: 35, text: "tilt arm up 5 degrees", delta: [0.0, 0.0, 0.0, 0.0, -5.0, 0.0, null]}
  - {id: 36, text: "tilt arm down 5 degrees", delta: [0.0, 0.0, 0.0, 0.0, 5.0, 0.0, null]}
  - {id: 37, text: "tilt arm down 15 degrees", delta: [0.0, 0.0, 0.0, 0.0, 15.0, 0.0, null]}
  - {id: 38, text: "tilt arm down 45 degrees", delta: [0.0, 0.0, 0.0, 0.0, 45.0, 0.0, null]}
  - {id: 39, text: "tilt arm down 90 degrees", delta: [0.0, 0.0, 0.0, 0.0, 90.0, 0.0, null]}
  - {id: 40, text: "yaw arm 90 degrees counterclockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, -90.0, null]}
  - {id: 41, text: "yaw arm 45 degrees counterclockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, -45.0, null]}
  - {id: 42, text: "yaw arm 15 degrees counterclockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, -15.0, null]}
  - {id: 43, text: "yaw arm 5 degrees counterclockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, -5.0, null]}
  - {id: 44, text: "yaw arm 5 degrees clockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, 5.0, null]}
  - {id: 45, text: "yaw arm 15 degrees clockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, 15.0, null]}
  - {id: 46, text: "yaw arm 45 degrees clockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, 45.0, null]}
  - {id: 47, text: "yaw arm 90 degrees clockwise", delta: [0.0, 0.0, 0.0, 0.0, 0.0, 90.0, null]}
  - {id: 48, text: "close gripper", delta: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
  - {id: 49, text: "open gripper", delta: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]}
