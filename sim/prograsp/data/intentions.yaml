# IM-Dial-sim intention table (PROGrasp §4.3, §4.4.1): an intention-oriented instruction never names the
# target's category; the objects that satisfy it are those of `categories` (keys of sim/world/objects.py's
# CATEGORIES). `verb` (optional) fits every category of the intention: "Do you want to <verb> the red can?".
# `held_out` lists the categories of the test-unseen split: no train, val, test-seen or test-cluttered
# scene contains them.
held_out: [kiwi, milk_carton, marker, battery, stamp, rubber_duck, headphones, vase, candle, mouse]

intentions:
  - id: thirsty
    categories: [bottle, can, cup, mug, milk_carton]
    verb: drink from
    phrasings: ["I am thirsty.", "I'd like something to drink.", "My throat is so dry.",
                "Could you get me a drink?", "I need something to drink."]
  - id: hungry
    categories: [apple, banana, bread, donut, orange, pear, peach, kiwi, strawberry]
    verb: eat
    phrasings: ["I am hungry.", "I'd like something to eat.", "My stomach is growling.",
                "I skipped lunch today.", "I could use a snack."]
  - id: write_down
    categories: [pen, pencil, marker]
    verb: write with
    phrasings: ["I want to write something down.", "I need to jot down a phone number.",
                "Give me something to write with.", "I have to sign this form."]
  - id: battery_low
    categories: [charger, battery]
    phrasings: ["My device runs out of battery.", "My phone is about to die.",
                "My laptop is almost dead.", "I need to charge my phone."]
  - id: sweet_tooth
    categories: [donut, strawberry, peach, banana]
    verb: eat
    phrasings: ["I want something sweet.", "I'm craving something sugary.", "I need a sweet treat."]
  - id: vitamin_c
    categories: [orange, lemon, kiwi, strawberry]
    verb: eat
    phrasings: ["I think I need some vitamin C.", "I feel like I'm catching a cold, I need vitamins.",
                "Something with lots of vitamin C, please."]
  - id: healthy_snack
    categories: [apple, carrot, pear, banana]
    verb: eat
    phrasings: ["I want a healthy snack.", "I'm on a diet but a little hungry.",
                "Something healthy to munch on, please."]
  - id: breakfast
    categories: [egg, bread, milk_carton]
    phrasings: ["I want to make breakfast.", "It's time for breakfast.", "I'm making breakfast for the kids."]
  - id: eat_soup
    categories: [spoon, bowl]
    phrasings: ["I want to eat some soup.", "The soup is ready.", "I'd like to have cereal."]
  - id: set_table
    categories: [fork, spoon, plate]
    phrasings: ["I'm setting the table for dinner.", "Dinner is served, I need cutlery.",
                "I want to eat my pasta."]
  - id: wash_dishes
    categories: [sponge, soap]
    phrasings: ["I have to wash the dishes.", "The dishes are dirty.", "I'm going to clean the sink."]
  - id: spill
    categories: [sponge, tissue_box]
    phrasings: ["I spilled my coffee.", "Oops, there's water all over the table.",
                "I need to wipe up this mess."]
  - id: make_tea
    categories: [kettle, mug, cup]
    phrasings: ["I want to make some tea.", "I'd love some hot tea.", "Let's have tea together."]
  - id: read
    categories: [book, notebook]
    verb: read
    phrasings: ["I want to read something.", "I'm bored, I'd like to read.",
                "I want to look at my notes."]
  - id: fix_mistake
    categories: [eraser, tape]
    phrasings: ["I made a mistake in my homework.", "I need to fix a spelling mistake.",
                "I wrote the wrong word."]
  - id: attach_papers
    categories: [stapler, tape]
    phrasings: ["I need to keep these papers together.", "These pages keep falling apart.",
                "I have to attach the receipt to the form."]
  - id: measure
    categories: [ruler, tape]
    phrasings: ["I need to measure this.", "How long is this box? I have to measure it.",
                "I need to draw a straight line."]
  - id: calculate
    categories: [calculator, phone]
    phrasings: ["I need to add up these numbers.", "I have to calculate the bill.",
                "What's 17 times 23? I need to work it out."]
  - id: call_someone
    categories: [phone, headphones]
    phrasings: ["I want to call my mom.", "I have a video call in a minute.", "I need to call a taxi."]
  - id: listen_music
    categories: [headphones, phone]
    phrasings: ["I want to listen to music.", "I'd like to hear a podcast.", "Let me play some songs."]
  - id: play_video_game
    categories: [game_controller, keyboard, mouse]
    phrasings: ["I want to play a video game.", "Let's play a computer game.", "I'm in the mood for gaming."]
  - id: use_computer
    categories: [keyboard, mouse]
    phrasings: ["I need to work on my computer.", "My computer is missing something to control it.",
                "I want to type an email."]
  - id: watch_tv
    categories: [remote, phone]
    phrasings: ["I want to change the channel.", "The TV is too loud.", "Let's watch a movie."]
  - id: bored_kid
    categories: [ball, dice, toy_car, block, star, rubber_duck]
    verb: play with
    phrasings: ["My kid is bored.", "I want to play a game with my son.", "The children want to play."]
  - id: board_game
    categories: [dice, star, block]
    phrasings: ["Let's play a board game.", "It's my turn in the game.", "We need game pieces."]
  - id: bath_time
    categories: [rubber_duck, soap, sponge]
    phrasings: ["It's bath time for the baby.", "I'm going to take a bath.", "The baby needs a bath."]
  - id: brush_teeth
    categories: [toothbrush, toothpaste]
    phrasings: ["I want to brush my teeth.", "My breath smells after lunch.", "Time to clean my teeth."]
  - id: dirty_hands
    categories: [soap, tissue_box, sponge]
    phrasings: ["My hands are dirty.", "I got paint on my hands.", "I need to clean my hands."]
  - id: power_out
    categories: [candle, phone]
    phrasings: ["The power went out.", "It's too dark in here.", "I need some light."]
  - id: flowers
    categories: [vase, jar, bottle]
    phrasings: ["I bought some flowers.", "Where can I put these roses?", "I want to put flowers in water."]
  - id: pay
    categories: [wallet, phone]
    phrasings: ["I need to pay for the groceries.", "The delivery guy is waiting for the money.",
                "I have to pay the bill."]
  - id: put_away
    categories: [box, jar, bowl]
    phrasings: ["I need to put these small things away.", "I want to store these buttons.",
                "Something to keep the coins in, please."]
  - id: send_letter
    categories: [stamp, pen]
    phrasings: ["I want to send a letter.", "I have to mail this postcard.", "I'm writing to my grandma."]
  - id: bake_cake
    categories: [egg, milk_carton, bowl]
    phrasings: ["I want to bake a cake.", "Let's make pancakes.", "I'm mixing the dough."]
  - id: smoothie
    categories: [banana, strawberry, peach, kiwi]
    phrasings: ["I want to make a smoothie.", "I'd like a fruit shake.", "Let's blend something fruity."]
  - id: serve_cake
    categories: [plate, fork]
    phrasings: ["I want to serve the cake.", "Let's cut the birthday cake.", "The dessert is ready."]
  - id: water_plant
    categories: [bottle, cup, jar, kettle]
    phrasings: ["The plant needs water.", "My plant looks dry.", "I want to water the flowers."]
  - id: hot_drink
    categories: [kettle, mug, cup]
    phrasings: ["I'm cold, I want something hot to drink.", "I need a coffee.", "I'd like hot chocolate."]
  - id: runny_nose
    categories: [tissue_box, lemon]
    phrasings: ["I have a runny nose.", "I think I'm getting a cold.", "I keep sneezing."]
  - id: wrap_present
    categories: [box, tape, scissors]
    phrasings: ["I want to wrap a present.", "It's my friend's birthday, I need to pack the gift.",
                "I'm preparing a gift."]
  - id: draw_picture
    categories: [pencil, marker, pen]
    verb: draw with
    phrasings: ["I want to draw a picture.", "I feel like sketching.", "My daughter wants to draw."]
  - id: study
    categories: [book, notebook, calculator]
    phrasings: ["I need to study for my exam.", "I have homework to do.", "Let me prepare for the test."]
  - id: craft
    categories: [scissors, tape, ruler]
    phrasings: ["I want to make a paper craft.", "I'm building a cardboard model.", "I need to cut this paper."]
  - id: fruit
    categories: [apple, orange, banana, pear, peach, kiwi, strawberry]
    verb: eat
    phrasings: ["I'd like some fruit.", "Something fresh, please.", "I want a piece of fruit."]
