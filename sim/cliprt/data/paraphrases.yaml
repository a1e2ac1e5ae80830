# Paraphrases of the 50 Fig. 5.3 supervisions, from `python -m ela.sim.cliprt.paraphrase_gen`.
actions:
  0:
    text: move arm back by 20cm
    arm: [-0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - can you move the arm back by 20 cm
    - can you bring it closer to me a long way
    - okay, move backwards 20 cm
    - bring the arm toward me by 200 mm
    - okay, move the gripper closer to me 0.2 m
    - shift backwards quite a lot
    - can you pull back a long way
    - okay, come back 20 cm
    - could you go backward 20cm
    - could you move back a great deal
    - pull the arm back by twenty centimetres
    - now move the arm back by 200 mm
    - bring it closer to me a great deal
    - could you move backwards by 200 mm
    - okay, bring the arm toward me by 20 cm
    - please move the gripper closer to me twenty centimeters
    - okay, shift backwards a great deal
    - pull back quite a lot please
  1:
    text: move arm back by 10cm
    arm: [-0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - now shift backwards
    - okay, move back
    - please bring the arm toward me by ten centimetres
    - now go backward by 10 cm
    - bring it closer to me please
    - move backwards by 100 mm please
    - come back ten centimetres
    - move the arm back 0.1 m
    - could you move the gripper closer to me by 10 cm
    - okay, pull the arm back 100 mm
    - please pull back
    - could you bring the arm toward me by ten centimeters
    - could you go backward 0.1 m
    - can you move backwards ten centimetres
    - come back by 0.1 m please
    - move the arm back by 100 mm please
    - move the gripper closer to me ten centimeters
    - pull the arm back by 0.1 m please
  2:
    text: move arm back by 5cm
    arm: [-0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - please bring it closer to me a small amount
    - come back by five centimetres
    - now shift backwards a bit
    - pull the arm back by five centimetres please
    - okay, bring the arm toward me by five centimeters
    - now move the arm back by five centimetres
    - pull back a little bit please
    - move backwards by 50 mm
    - move back somewhat
    - can you go backward 5 cm
    - can you move the gripper closer to me by 5cm
    - okay, bring it closer to me a little
    - okay, come back 50 mm
    - shift backwards somewhat
    - can you pull the arm back five centimetres
    - bring the arm toward me five centimeters
    - can you move the arm back five centimetres
    - pull back somewhat please
  3:
    text: move arm back by 1cm
    arm: [-0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you bring the arm toward me by 1cm
    - now pull back a tiny bit
    - move backwards one centimetre please
    - can you bring it closer to me slightly
    - go backward 10 mm please
    - could you come back 10 mm
    - move the gripper closer to me by ten millimetres
    - pull the arm back by 10 mm
    - please move the arm back by 1 cm
    - now shift backwards a tiny bit
    - now move back just a tiny bit
    - okay, bring the arm toward me 1cm
    - pull back just a tiny bit
    - can you move backwards 1 cm
    - now bring it closer to me a hair
    - now go backward one centimetre
    - come back a centimeter please
    - move the gripper closer to me 1 cm please
  4:
    text: move arm forward by 1cm
    arm: [0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - go forward a hair
    - slide ahead slightly
    - now forward 10 mm
    - okay, move forward a tad
    - go forward one centimetre
    - could you move the arm away from me 0.01 m
    - please move the gripper away from me ever so slightly
    - please bring the end effector forward ten millimetres
    - can you move ahead ten millimetres
    - move the arm forward one centimetre
    - can you push the gripper forward by one centimetre
    - okay, go forward a tad
    - now slide ahead a hair
    - please forward by one centimetre
    - move forward just a tiny bit
    - could you go forward by 10 mm
    - okay, move the arm away from me a centimeter
    - okay, move the gripper away from me just a tiny bit
  5:
    text: move arm forward by 5cm
    arm: [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - move the gripper away from me a little bit
    - now go forward a small amount
    - slide ahead a bit please
    - move the arm away from me five centimetres please
    - can you move the arm forward by 5cm
    - bring the end effector forward by five centimetres
    - now push the gripper forward five centimetres
    - okay, forward 5 cm
    - now move ahead by five centimeters
    - could you move forward a little bit
    - go forward 0.05 m
    - move the gripper away from me a small amount
    - go forward a little
    - now slide ahead a small amount
    - now move the arm away from me by 5 cm
    - okay, move the arm forward five centimeters
    - bring the end effector forward by 5cm
    - could you push the gripper forward 50 mm
  6:
    text: move arm forward by 10cm
    arm: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - okay, go forward
    - please move the arm forward by 10cm
    - could you move the arm away from me ten centimeters
    - please go forward by ten centimetres
    - can you move the gripper away from me
    - okay, move ahead by 10 cm
    - slide ahead please
    - push the gripper forward 10 cm please
    - can you forward by ten centimetres
    - bring the end effector forward 0.1 m please
    - could you move forward
    - could you move the arm forward 10 cm
    - can you move the arm away from me by 10cm
    - could you go forward by ten centimeters
    - move ahead 10 cm
    - push the gripper forward 100 mm please
    - forward 100 mm
    - could you bring the end effector forward by 10cm
  7:
    text: move arm forward by 20cm
    arm: [0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - push the gripper forward twenty centimeters please
    - move the arm forward by twenty centimeters please
    - move the arm away from me 20 cm
    - please bring the end effector forward by twenty centimeters
    - could you go forward a lot
    - can you move forward a great deal
    - could you forward 200 mm
    - please move the gripper away from me quite a lot
    - now move ahead 0.2 m
    - okay, slide ahead a great deal
    - okay, go forward by 0.2 m
    - push the gripper forward by 20 cm please
    - move the arm forward by 20cm
    - now move the arm away from me twenty centimetres
    - could you bring the end effector forward 0.2 m
    - now go forward a long way
    - can you move forward a long way
    - can you forward by twenty centimetres
  8:
    text: move arm to the right by 20cm
    arm: [0.0, -0.2, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you move to the right a long way
    - okay, slide the gripper right twenty centimeters
    - now move the arm rightwards by 0.2 m
    - go right by 200 mm please
    - shift the arm to the right 200 mm
    - could you move right 20cm
    - slide the arm to the right a lot
    - okay, move by twenty centimetres to the right
    - could you shift right a long way
    - okay, go right a lot
    - can you move to the right a great deal
    - could you slide the gripper right by 200 mm
    - now move the arm rightwards 200 mm
    - okay, go right by 20 cm
    - please shift the arm to the right by twenty centimeters
    - now move right by 20 cm
    - slide the arm to the right quite a lot
    - okay, move 20 cm to the right
  9:
    text: move arm to the right by 10cm
    arm: [0.0, -0.1, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - can you go right ten centimeters
    - go right
    - okay, move to the right
    - now shift right
    - please slide the gripper right by 10 cm
    - can you move by ten centimeters to the right
    - could you shift the arm to the right by 0.1 m
    - okay, move the arm rightwards by 10cm
    - please move right by 10 cm
    - slide the arm to the right please
    - okay, go right ten centimetres
    - now slide the gripper right 10cm
    - can you move by ten centimetres to the right
    - shift the arm to the right by 10 cm please
    - move the arm rightwards by ten centimetres
    - now move right 0.1 m
    - now go right by ten centimeters
    - can you slide the gripper right by ten centimetres
  10:
    text: move arm to the right by 5cm
    arm: [0.0, -0.05, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - go right a bit
    - move to the right somewhat please
    - could you go right five centimetres
    - slide the gripper right 0.05 m
    - okay, move the arm rightwards 5 cm
    - please move five centimetres to the right
    - could you slide the arm to the right somewhat
    - okay, shift right a small amount
    - can you move right by 5 cm
    - shift the arm to the right five centimeters
    - could you nudge the arm right 0.05 m
    - could you go right a small amount
    - now move to the right a little
    - please go right by 5 cm
    - slide the gripper right by 0.05 m please
    - move the arm rightwards by five centimeters
    - can you move five centimeters to the right
    - could you slide the arm to the right a bit
  11:
    text: move arm to the right by 1cm
    arm: [0.0, -0.01, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - nudge the arm right by 0.01 m
    - okay, move right one centimetre
    - go right a tiny bit
    - move by 1 cm to the right
    - shift the arm to the right 10 mm
    - go right by ten millimetres please
    - okay, move the arm rightwards one centimetre
    - can you shift right ever so slightly
    - okay, slide the gripper right by 1cm
    - move to the right slightly please
    - okay, slide the arm to the right just a tiny bit
    - nudge the arm right 0.01 m
    - please move right a centimeter
    - okay, go right just a tiny bit
    - move by one centimetre to the right
    - please shift the arm to the right by one centimetre
    - please go right 0.01 m
    - move the arm rightwards by ten millimetres
  12:
    text: move arm to the left by 1cm
    arm: [0.0, 0.01, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - shift the arm to the left by 1 cm
    - slide the gripper left by 1 cm please
    - slide the arm to the left a smidge please
    - okay, go left ten millimetres
    - could you move the arm leftwards by 1cm
    - please nudge the arm left by 1 cm
    - okay, move to the left a hair
    - could you shift left a smidge
    - move left by 1 cm please
    - go left a tad
    - please move a centimeter to the left
    - shift the arm to the left by 10 mm please
    - okay, slide the gripper left by ten millimetres
    - slide the arm to the left a tad
    - go left 0.01 m please
    - move the arm leftwards 10 mm please
    - could you nudge the arm left 0.01 m
    - can you move to the left slightly
  13:
    text: move arm to the left by 5cm
    arm: [0.0, 0.05, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - okay, go left a little
    - please go left by 0.05 m
    - nudge the arm left 0.05 m please
    - now shift the arm to the left by 50 mm
    - could you slide the gripper left five centimetres
    - move left by five centimetres please
    - okay, slide the arm to the left a small amount
    - shift left somewhat please
    - can you move the arm leftwards by 50 mm
    - now move 50 mm to the left
    - move to the left a little bit please
    - go left a small amount please
    - go left by five centimetres
    - please nudge the arm left by 50 mm
    - please shift the arm to the left by 5 cm
    - slide the gripper left 5 cm
    - move left by 50 mm
    - could you slide the arm to the left somewhat
  14:
    text: move arm to the left by 10cm
    arm: [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - go left
    - can you move left ten centimeters
    - shift left please
    - move to the left please
    - move the arm leftwards 0.1 m
    - now slide the arm to the left
    - can you go left 100 mm
    - could you move by 100 mm to the left
    - slide the gripper left by 10 cm
    - now shift the arm to the left by ten centimetres
    - please move left 10 cm
    - okay, move the arm leftwards by ten centimetres
    - go left by 100 mm
    - please move ten centimeters to the left
    - slide the gripper left ten centimetres
    - please shift the arm to the left by 100 mm
    - could you move left by 10cm
    - move the arm leftwards by 10 cm
  15:
    text: move arm to the left by 20cm
    arm: [0.0, 0.2, 0.0, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - move the arm leftwards twenty centimetres
    - go left by twenty centimetres
    - move to the left quite a lot please
    - slide the arm to the left quite a lot
    - now shift the arm to the left 200 mm
    - could you slide the gripper left 0.2 m
    - okay, go left a lot
    - please move left by 200 mm
    - shift left a lot
    - please move by 20cm to the left
    - okay, move the arm leftwards by 20 cm
    - go left twenty centimeters
    - could you move to the left a long way
    - slide the arm to the left a lot
    - shift the arm to the left by 200 mm
    - slide the gripper left 20cm please
    - go left a great deal
    - please move left 0.2 m
  16:
    text: lower arm by 20cm
    arm: [0.0, 0.0, -0.2, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you bring the arm down 200 mm
    - now lower the arm twenty centimeters
    - descend twenty centimetres
    - move down by 200 mm
    - please go down quite a lot
    - okay, move the end effector downwards 20 cm
    - move down a great deal
    - a lot lower
    - okay, drop the gripper by twenty centimeters
    - please go down by twenty centimeters
    - can you lower the gripper a great deal
    - bring the arm down 20 cm please
    - could you lower the arm twenty centimetres
    - descend by twenty centimetres please
    - can you move down twenty centimetres
    - could you go down a long way
    - please move the end effector downwards 20cm
    - move down a long way please
  17:
    text: lower arm by 10cm
    arm: [0.0, 0.0, -0.1, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - okay, go down ten centimeters
    - now lower the gripper
    - move the end effector downwards 100 mm
    - lower the arm 10cm
    - could you drop the gripper 10 cm
    - descend 0.1 m
    - okay, bring the arm down 100 mm
    - please move down
    - can you move down ten centimeters
    - lower
    - now go down
    - go down by 100 mm
    - can you move the end effector downwards 10cm
    - now lower the arm ten centimeters
    - could you drop the gripper by 100 mm
    - descend by 100 mm please
    - bring the arm down 10cm please
    - okay, move down 100 mm
  18:
    text: lower arm by 5cm
    arm: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - drop the gripper five centimeters please
    - lower the arm by five centimetres please
    - move the end effector downwards by five centimetres
    - go down a small amount
    - can you descend by five centimeters
    - okay, lower the gripper a small amount
    - please move down a small amount
    - a little lower
    - now go down by five centimeters
    - could you move down by 50 mm
    - bring the arm down five centimeters please
    - now drop the gripper by 5 cm
    - lower the arm five centimeters
    - move the end effector downwards by five centimeters
    - go down a bit
    - now descend by five centimetres
    - lower the gripper somewhat
    - okay, move down somewhat
  19:
    text: lower arm by 1cm
    arm: [0.0, 0.0, -0.01, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - drop the gripper 0.01 m
    - go down a tiny bit
    - go down by 1 cm
    - can you lower the gripper a tad
    - could you move down by 1 cm
    - can you lower the arm 1cm
    - please move down ever so slightly
    - now bring the arm down by ten millimetres
    - a tiny bit lower
    - descend by one centimetre
    - please move the end effector downwards a centimeter
    - okay, drop the gripper by one centimetre
    - okay, go down a tad
    - okay, go down by ten millimetres
    - now lower the gripper a smidge
    - now move down 1 cm
    - please lower the arm 0.01 m
    - move down a tad
  20:
    text: raise arm up by 1cm
    arm: [0.0, 0.0, 0.01, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - can you go up a tad
    - please raise the arm 1 cm
    - lift the gripper by 1 cm
    - now lift the gripper slightly
    - raise the arm a tiny bit please
    - can you lift it up a centimeter
    - move up by 1 cm please
    - please bring the arm up by 1 cm
    - slightly higher
    - go up 1 cm please
    - please move the end effector upwards by 1 cm
    - go up a smidge
    - raise the arm by 0.01 m
    - please lift the gripper 1 cm
    - can you lift the gripper a tad
    - now raise the arm a hair
    - lift it up 10 mm
    - move up by 0.01 m please
  21:
    text: raise arm up by 5cm
    arm: [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - now move up by 50 mm
    - okay, lift the gripper 0.05 m
    - can you lift the gripper a little
    - raise the arm a small amount please
    - okay, go up a bit
    - can you bring the arm up 5cm
    - okay, move the end effector upwards five centimetres
    - could you lift it up by 0.05 m
    - raise the arm by five centimeters
    - a little higher
    - go up by five centimeters please
    - okay, move up by 5cm
    - okay, lift the gripper five centimetres
    - lift the gripper a little bit
    - could you raise the arm somewhat
    - go up a little
    - can you bring the arm up by 5 cm
    - move the end effector upwards by five centimetres
  22:
    text: raise arm up by 10cm
    arm: [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - can you go up
    - could you raise the arm 100 mm
    - now move the end effector upwards by ten centimetres
    - lift the gripper by 10 cm please
    - now lift it up by ten centimeters
    - could you lift the gripper
    - okay, bring the arm up 10 cm
    - go up ten centimeters please
    - okay, move up by 0.1 m
    - higher
    - raise the arm
    - raise the arm by 10 cm
    - could you move the end effector upwards by 10 cm
    - could you lift the gripper by ten centimeters
    - please lift it up 10 cm
    - can you bring the arm up by ten centimeters
    - go up by 100 mm
    - now move up ten centimeters
  23:
    text: raise arm up by 20cm
    arm: [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - can you lift the gripper twenty centimeters
    - okay, move up 0.2 m
    - can you move the end effector upwards 200 mm
    - could you go up quite a lot
    - quite a lot higher
    - now raise the arm by 20 cm
    - could you bring the arm up by twenty centimeters
    - raise the arm a lot
    - okay, lift the gripper quite a lot
    - can you go up 200 mm
    - now lift it up by twenty centimetres
    - okay, lift the gripper 20 cm
    - now move up by twenty centimeters
    - could you move the end effector upwards by 200 mm
    - now go up a long way
    - a lot higher
    - raise the arm 20cm please
    - bring the arm up 20 cm
  24:
    text: roll arm 90 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, -90.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you roll by 90° counter-clockwise
    - could you roll the gripper anticlockwise by ninety degrees
    - can you roll to the right quite a lot
    - roll the wrist counterclockwise by ninety degrees
    - could you roll the arm counterclockwise quite a lot
    - roll right 90°
    - please roll the arm by ninety degrees counterclockwise
    - could you roll right quite a lot
    - roll the end effector to the right by 90° please
    - roll 90 deg counter-clockwise please
    - now roll the gripper anticlockwise a quarter turn
    - can you roll to the right a lot
    - roll the wrist counterclockwise 90 deg
    - okay, roll the arm counterclockwise a lot
    - okay, roll right 90 degrees
    - could you roll the arm by 90° counterclockwise
    - roll right a lot
    - could you roll the end effector to the right 90 degrees
  25:
    text: roll arm 45 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, -45.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you roll the gripper anticlockwise 45 deg
    - can you roll right by 45°
    - okay, roll the wrist counterclockwise 45 degrees
    - please roll the arm counterclockwise
    - please roll the end effector to the right 45 deg
    - roll by forty five degrees counter-clockwise please
    - now roll the arm by forty five degrees counterclockwise
    - could you roll right
    - roll to the right
    - please roll the gripper anticlockwise forty five degrees
    - please roll right forty-five degrees
    - can you roll the wrist counterclockwise forty-five degrees
    - roll the end effector to the right forty-five degrees please
    - please roll by 45° counter-clockwise
    - roll the arm 45° counterclockwise
    - now roll the gripper anticlockwise by forty five degrees
    - can you roll right 45°
    - roll the wrist counterclockwise by 45°
  26:
    text: roll arm 15 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, -15.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you roll the arm counterclockwise a little
    - could you roll by 15° counter-clockwise
    - roll right a little bit
    - please roll right by 15°
    - could you roll the end effector to the right fifteen degrees
    - could you roll to the right a bit
    - can you roll the gripper anticlockwise 15 deg
    - okay, roll the wrist counterclockwise 15 deg
    - roll the arm by 15 degrees counterclockwise
    - now roll the arm counterclockwise a little bit
    - roll 15° counter-clockwise please
    - please roll right a little
    - okay, roll right by 15 deg
    - roll the end effector to the right by 15 deg please
    - could you roll to the right a little
    - now roll the gripper anticlockwise 15°
    - roll the wrist counterclockwise by 15 degrees
    - can you roll the arm 15° counterclockwise
  27:
    text: roll arm 5 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, -5.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - roll the gripper anticlockwise by 5 deg please
    - roll by 5 deg counter-clockwise please
    - roll the arm by 5° counterclockwise please
    - okay, roll right 5°
    - roll right a hair
    - roll the arm counterclockwise a tiny bit
    - can you roll to the right a tiny bit
    - please roll the wrist counterclockwise 5 deg
    - roll the end effector to the right 5 deg
    - roll the gripper anticlockwise 5°
    - roll by 5 degrees counter-clockwise please
    - can you roll the arm 5 deg counterclockwise
    - could you roll right 5 degrees
    - roll right a tiny bit please
    - roll the arm counterclockwise just a touch
    - roll to the right just a touch please
    - roll the wrist counterclockwise by 5°
    - now roll the end effector to the right by 5 deg
  28:
    text: roll arm 5 degrees clockwise
    arm: [0.0, 0.0, 0.0, 5.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - could you roll the end effector to the left 5°
    - now roll five degrees clockwise
    - roll left by 5 degrees please
    - could you roll the gripper clockwise by five degrees
    - can you roll the wrist clockwise by 5 deg
    - okay, roll the arm clockwise just a touch
    - please roll the arm by 5° clockwise
    - roll to the left slightly please
    - roll left slightly
    - roll the end effector to the left by 5 degrees please
    - could you roll by 5° clockwise
    - now roll left by 5 deg
    - okay, roll the gripper clockwise 5 degrees
    - okay, roll the wrist clockwise by 5°
    - can you roll the arm clockwise a tiny bit
    - can you roll the arm by 5 degrees clockwise
    - now roll to the left just a touch
    - okay, roll left a tiny bit
  29:
    text: roll arm 15 degrees clockwise
    arm: [0.0, 0.0, 0.0, 15.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - roll the arm clockwise a little bit
    - roll left a bit
    - roll to the left a little
    - okay, roll the end effector to the left 15 deg
    - roll the gripper clockwise 15° please
    - roll left 15 deg please
    - roll by 15 degrees clockwise please
    - could you roll the arm 15 degrees clockwise
    - now roll the wrist clockwise 15 deg
    - can you roll the arm clockwise a bit
    - roll left a little please
    - roll to the left a little bit
    - roll the end effector to the left 15° please
    - now roll the gripper clockwise by fifteen degrees
    - can you roll left by 15°
    - please roll by 15 deg clockwise
    - roll the arm 15° clockwise please
    - roll the wrist clockwise by 15 degrees please
  30:
    text: roll arm 45 degrees clockwise
    arm: [0.0, 0.0, 0.0, 45.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - okay, roll left
    - can you roll by 45 degrees clockwise
    - roll the arm by 45 deg clockwise
    - roll the end effector to the left forty-five degrees
    - now roll to the left
    - could you roll the gripper clockwise by 45 degrees
    - can you roll the wrist clockwise by 45 deg
    - now roll left by 45 deg
    - could you roll the arm clockwise
    - roll forty-five degrees clockwise please
    - roll the arm 45 degrees clockwise
    - roll the end effector to the left 45° please
    - roll the gripper clockwise by forty five degrees
    - roll the wrist clockwise forty five degrees
    - roll left 45 deg
    - okay, roll 45 deg clockwise
    - roll the arm by 45 degrees clockwise
    - now roll the end effector to the left by 45°
  31:
    text: roll arm 90 degrees clockwise
    arm: [0.0, 0.0, 0.0, 90.0, 0.0, 0.0]
    gripper: null
    paraphrases:
    - please roll by 90° clockwise
    - now roll left a lot
    - could you roll the end effector to the left 90°
    - please roll the arm by 90 degrees clockwise
    - please roll to the left quite a lot
    - roll the arm clockwise quite a lot
    - can you roll the gripper clockwise a quarter turn
    - can you roll left by 90 degrees
    - please roll the wrist clockwise by ninety degrees
    - now roll 90° clockwise
    - now roll left quite a lot
    - please roll the end effector to the left a quarter turn
    - roll the arm 90° clockwise
    - please roll to the left a lot
    - okay, roll the arm clockwise a lot
    - okay, roll the gripper clockwise 90°
    - could you roll left by 90°
    - roll the wrist clockwise 90 degrees
  32:
    text: tilt arm up 90 degrees
    arm: [0.0, 0.0, 0.0, 0.0, -90.0, 0.0]
    gripper: null
    paraphrases:
    - tip the gripper up by 90°
    - could you tip the gripper upwards quite a lot
    - can you tilt up quite a lot
    - can you tilt upwards by 90°
    - okay, pitch the end effector up by 90°
    - okay, tilt the gripper upward ninety degrees
    - okay, pitch the arm up a lot
    - pitch up ninety degrees
    - tilt the arm up a quarter turn
    - tip the gripper up by 90 deg please
    - okay, tip the gripper upwards a lot
    - please tilt up a lot
    - can you tilt upwards by 90 deg
    - could you pitch the end effector up 90 deg
    - tilt the gripper upward 90 deg please
    - pitch the arm up quite a lot
    - could you pitch up a quarter turn
    - can you tilt the arm up by 90°
  33:
    text: tilt arm up 45 degrees
    arm: [0.0, 0.0, 0.0, 0.0, -45.0, 0.0]
    gripper: null
    paraphrases:
    - okay, pitch the end effector up forty-five degrees
    - can you tilt upwards 45°
    - can you pitch the arm up
    - can you tip the gripper up by forty five degrees
    - please tilt the arm up 45°
    - pitch up 45 degrees
    - okay, tilt up
    - could you tilt the gripper upward 45°
    - now tip the gripper upwards
    - pitch the end effector up by 45 degrees please
    - tilt upwards by 45 degrees
    - could you tip the gripper up 45 deg
    - tilt the arm up 45 degrees
    - please pitch up forty five degrees
    - can you tilt the gripper upward by 45°
    - please pitch the end effector up by 45 deg
    - can you tilt upwards 45 deg
    - okay, tip the gripper up by 45 degrees
  34:
    text: tilt arm up 15 degrees
    arm: [0.0, 0.0, 0.0, 0.0, -15.0, 0.0]
    gripper: null
    paraphrases:
    - can you tip the gripper upwards a little
    - pitch the end effector up by 15° please
    - tilt the arm up 15 degrees please
    - could you tilt up a bit
    - pitch the arm up a little bit
    - pitch up 15° please
    - now tilt upwards by 15°
    - can you tip the gripper up 15°
    - tilt the gripper upward by 15° please
    - can you tip the gripper upwards a little bit
    - pitch the end effector up fifteen degrees please
    - please tilt the arm up 15°
    - tilt up a little bit please
    - could you pitch the arm up a little
    - pitch up by 15° please
    - could you tilt upwards 15 deg
    - now tip the gripper up by 15 degrees
    - tilt the gripper upward 15°
  35:
    text: tilt arm up 5 degrees
    arm: [0.0, 0.0, 0.0, 0.0, -5.0, 0.0]
    gripper: null
    paraphrases:
    - please tip the gripper upwards just a touch
    - pitch up 5 deg
    - tilt the arm up 5 degrees please
    - tip the gripper up 5 deg
    - now tilt the gripper upward by five degrees
    - tilt upwards by 5°
    - pitch the end effector up 5 deg
    - could you pitch the arm up slightly
    - now tilt up slightly
    - tip the gripper upwards a hair please
    - please pitch up by 5 degrees
    - can you tilt the arm up 5 deg
    - now tip the gripper up by five degrees
    - okay, tilt the gripper upward five degrees
    - please tilt upwards five degrees
    - pitch the end effector up five degrees please
    - now pitch the arm up a tiny bit
    - please tilt up just a touch
  36:
    text: tilt arm down 5 degrees
    arm: [0.0, 0.0, 0.0, 0.0, 5.0, 0.0]
    gripper: null
    paraphrases:
    - okay, tilt down a hair
    - could you tip the gripper downwards a hair
    - okay, pitch the arm down just a touch
    - can you tilt downwards 5 degrees
    - please tip the gripper down by 5 deg
    - pitch the end effector down 5°
    - can you tilt the arm down five degrees
    - please tilt the gripper downward five degrees
    - pitch down 5 deg
    - tilt down a tiny bit
    - tip the gripper downwards just a touch
    - please pitch the arm down a tiny bit
    - tilt downwards by five degrees
    - tip the gripper down by 5°
    - okay, pitch the end effector down by five degrees
    - now tilt the arm down by 5°
    - could you tilt the gripper downward by 5 degrees
    - pitch down by 5 deg
  37:
    text: tilt arm down 15 degrees
    arm: [0.0, 0.0, 0.0, 0.0, 15.0, 0.0]
    gripper: null
    paraphrases:
    - please tip the gripper downwards a little bit
    - please pitch the end effector down 15 degrees
    - can you tilt the arm down by 15 deg
    - tilt downwards by 15 degrees
    - can you tip the gripper down 15 degrees
    - could you tilt down a little bit
    - tilt the gripper downward by fifteen degrees please
    - please pitch the arm down a bit
    - pitch down fifteen degrees
    - tip the gripper downwards a bit
    - pitch the end effector down by 15°
    - tilt the arm down by 15°
    - tilt downwards 15 degrees
    - please tip the gripper down by 15 deg
    - please tilt down a little
    - could you tilt the gripper downward fifteen degrees
    - okay, pitch the arm down a little bit
    - okay, pitch down 15°
  38:
    text: tilt arm down 45 degrees
    arm: [0.0, 0.0, 0.0, 0.0, 45.0, 0.0]
    gripper: null
    paraphrases:
    - can you pitch the end effector down by forty five degrees
    - tip the gripper down 45 deg
    - please tilt downwards 45°
    - please pitch the arm down
    - okay, tilt the gripper downward forty five degrees
    - can you tip the gripper downwards
    - pitch down 45 degrees
    - tilt the arm down forty-five degrees please
    - now tilt down
    - can you pitch the end effector down by 45 degrees
    - now tip the gripper down forty five degrees
    - tilt downwards by forty five degrees
    - tilt the gripper downward by forty five degrees please
    - pitch down by forty five degrees
    - can you tilt the arm down 45 degrees
    - pitch the end effector down by 45°
    - please tip the gripper down forty-five degrees
    - now tilt downwards by 45 deg
  39:
    text: tilt arm down 90 degrees
    arm: [0.0, 0.0, 0.0, 0.0, 90.0, 0.0]
    gripper: null
    paraphrases:
    - please pitch the end effector down 90 deg
    - now tip the gripper downwards a lot
    - could you tip the gripper down by 90 deg
    - pitch the arm down quite a lot
    - okay, tilt the gripper downward by 90°
    - pitch down 90 degrees please
    - please tilt downwards a quarter turn
    - now tilt down a lot
    - now tilt the arm down 90°
    - please pitch the end effector down by 90 deg
    - tip the gripper downwards quite a lot please
    - tip the gripper down 90°
    - pitch the arm down a lot
    - please tilt the gripper downward by ninety degrees
    - pitch down 90° please
    - tilt downwards 90 deg please
    - tilt down quite a lot
    - tilt the arm down by 90 deg
  40:
    text: yaw arm 90 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, -90.0]
    gripper: null
    paraphrases:
    - could you swivel the arm left a quarter turn
    - yaw left by ninety degrees please
    - can you yaw the arm left quite a lot
    - now turn the arm left 90°
    - yaw anticlockwise 90 deg
    - please swivel counter-clockwise by 90°
    - can you turn left a lot
    - swivel to the left a lot
    - yaw the arm a quarter turn counterclockwise
    - swivel the arm left 90 deg
    - yaw left by 90°
    - please yaw the arm left a lot
    - turn the arm left by 90 degrees please
    - yaw anticlockwise by 90° please
    - please swivel counter-clockwise by ninety degrees
    - could you turn left quite a lot
    - swivel to the left quite a lot
    - yaw the arm by ninety degrees counterclockwise
  41:
    text: yaw arm 45 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, -45.0]
    gripper: null
    paraphrases:
    - could you yaw the arm left
    - swivel counter-clockwise 45° please
    - can you yaw the arm forty five degrees counterclockwise
    - could you swivel the arm left by 45 deg
    - turn the arm left 45 deg
    - yaw anticlockwise 45°
    - please yaw left 45 deg
    - please swivel to the left
    - now turn left
    - swivel counter-clockwise 45 degrees
    - okay, yaw the arm forty-five degrees counterclockwise
    - swivel the arm left 45°
    - please turn the arm left by 45 deg
    - please yaw anticlockwise 45 degrees
    - yaw left 45 degrees please
    - now swivel counter-clockwise forty five degrees
    - yaw the arm by 45 deg counterclockwise
    - okay, swivel the arm left by 45°
  42:
    text: yaw arm 15 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, -15.0]
    gripper: null
    paraphrases:
    - yaw the arm left a little bit
    - now swivel counter-clockwise by fifteen degrees
    - now yaw the arm 15 deg counterclockwise
    - please swivel the arm left fifteen degrees
    - can you turn left a little
    - now turn the arm left by 15°
    - could you yaw anticlockwise 15°
    - could you swivel to the left a bit
    - yaw left by 15°
    - can you yaw the arm left a bit
    - could you swivel counter-clockwise by 15 degrees
    - okay, yaw the arm by fifteen degrees counterclockwise
    - swivel the arm left 15 degrees please
    - now turn left a bit
    - okay, turn the arm left by 15 degrees
    - yaw anticlockwise fifteen degrees
    - please swivel to the left a little
    - can you yaw left fifteen degrees
  43:
    text: yaw arm 5 degrees counterclockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, -5.0]
    gripper: null
    paraphrases:
    - swivel the arm left by 5 degrees
    - okay, yaw the arm 5 deg counterclockwise
    - please turn left a hair
    - swivel counter-clockwise by 5 degrees
    - okay, yaw anticlockwise by 5 degrees
    - could you yaw left by 5 deg
    - yaw the arm left slightly
    - turn the arm left 5°
    - can you swivel to the left a tiny bit
    - can you swivel the arm left five degrees
    - now yaw the arm 5° counterclockwise
    - okay, turn left a tiny bit
    - swivel counter-clockwise by 5 deg
    - could you yaw anticlockwise by 5°
    - yaw left by 5 degrees
    - yaw the arm left a hair please
    - now turn the arm left by five degrees
    - okay, swivel to the left a hair
  44:
    text: yaw arm 5 degrees clockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, 5.0]
    gripper: null
    paraphrases:
    - could you swivel to the right a tiny bit
    - please yaw right 5 deg
    - can you yaw the arm right a hair
    - swivel the arm right 5 deg
    - please turn the arm right 5 deg
    - turn right a tiny bit
    - please yaw the arm 5 deg clockwise
    - yaw clockwise 5°
    - swivel clockwise by 5°
    - okay, swivel to the right a hair
    - yaw right five degrees
    - could you yaw the arm right a tiny bit
    - could you swivel the arm right five degrees
    - can you turn the arm right 5°
    - now turn right a hair
    - now yaw the arm by 5 deg clockwise
    - okay, yaw clockwise by 5°
    - okay, swivel clockwise five degrees
  45:
    text: yaw arm 15 degrees clockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, 15.0]
    gripper: null
    paraphrases:
    - could you yaw right by fifteen degrees
    - yaw clockwise by 15 deg
    - turn the arm right 15 degrees
    - swivel the arm right 15°
    - now swivel to the right a little bit
    - can you yaw the arm by 15° clockwise
    - yaw the arm right a little bit
    - swivel clockwise 15 deg
    - can you turn right a bit
    - could you yaw right by 15 deg
    - now yaw clockwise 15°
    - now turn the arm right 15 deg
    - now swivel the arm right by 15 degrees
    - could you swivel to the right a bit
    - yaw the arm 15° clockwise please
    - can you yaw the arm right a little
    - can you swivel clockwise by 15 degrees
    - now turn right a little bit
  46:
    text: yaw arm 45 degrees clockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, 45.0]
    gripper: null
    paraphrases:
    - can you turn the arm right by 45°
    - please yaw the arm by 45° clockwise
    - could you yaw right forty five degrees
    - okay, swivel clockwise by 45 deg
    - could you turn right
    - yaw clockwise forty-five degrees
    - swivel to the right
    - swivel the arm right by 45 degrees please
    - can you yaw the arm right
    - turn the arm right 45 deg please
    - yaw the arm by 45 degrees clockwise
    - okay, yaw right 45 degrees
    - swivel clockwise by 45°
    - yaw clockwise by 45 deg
    - can you swivel the arm right forty five degrees
    - now turn the arm right by 45 degrees
    - could you yaw the arm 45 deg clockwise
    - please yaw right by 45 deg
  47:
    text: yaw arm 90 degrees clockwise
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, 90.0]
    gripper: null
    paraphrases:
    - please swivel the arm right ninety degrees
    - yaw right ninety degrees
    - turn right a lot
    - please swivel to the right a lot
    - please swivel clockwise by ninety degrees
    - yaw the arm 90° clockwise
    - please yaw the arm right a lot
    - please turn the arm right by 90 degrees
    - please yaw clockwise by 90 deg
    - swivel the arm right by 90° please
    - yaw right by 90 degrees please
    - turn right quite a lot
    - okay, swivel to the right quite a lot
    - now swivel clockwise ninety degrees
    - okay, yaw the arm ninety degrees clockwise
    - yaw the arm right quite a lot
    - could you turn the arm right a quarter turn
    - yaw clockwise 90 deg
  48:
    text: close gripper
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: 0.0
    paraphrases:
    - grip it tight
    - close the gripper
    - squeeze the gripper shut
    - close the gripper now
    - clamp down on it
    - pinch it
    - shut the fingers
    - please close the gripper
    - grab it
    - grasp the object
    - close the hand
    - grasp it
    - close your fingers
    - close it
    - grip the object
    - okay, grab it
    - shut the gripper
    - close the claw
  49:
    text: open gripper
    arm: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: 1.0
    paraphrases:
    - open up the gripper
    - open the fingers wide
    - open the gripper now
    - open it
    - release the gripper
    - open the gripper
    - unclamp the gripper
    - open the hand
    - open your fingers
    - release it
    - let go of the object
    - please open the gripper
    - open the claw
    - let go
    - release
    - let go of it
    - release the object
    - okay, let go
