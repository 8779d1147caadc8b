# Which sound labels (AudioSet display names) start an emergency search.
# A label must score at least its class's threshold in min_windows consecutive
# windows (windows ending at most max_hop_s apart; an isolated window, as the
# simulator's listen steps give, is judged alone). A class that fired stays quiet
# for debounce_s seconds (one fall is heard in several overlapping 4 s windows).
# The learned model's scores are calibrated so that 0.5 is the threshold chosen
# for each class on the validation split (perception/models/sed.json).
triggers:
  classes:
    fall:
      labels: ["Thump, thud", "Thunk"]
      threshold: 0.5
      min_windows: 2
    fire:
      # The CO alarm (temporal-four) starts the fire/CO response too.
      labels: ["Smoke detector, smoke alarm", "Fire alarm", "Carbon monoxide detector"]
      threshold: 0.5
      min_windows: 2
    distress:
      # "Call for help" is the keyword spotter's: "help", "help me", "call an ambulance"...
      labels: ["Screaming", "Shout", "Yell", "Call for help"]
      threshold: 0.5
      min_windows: 2
  # 4.5 s: a thud on a window boundary is heard by windows spanning 4 s (measured:
  # with 3 s, 2 of 10 live falls were reported twice).
  debounce_s: 4.5
  max_hop_s: 1.5
