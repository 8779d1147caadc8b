# Which sound labels (AudioSet display names) start an emergency search.
# A label must score at least its class's threshold; a class that fired stays quiet
# for debounce_s seconds (one fall is heard in several overlapping 4 s windows).
triggers:
  classes:
    fall:
      labels: ["Thump, thud", "Thunk"]
      threshold: 0.5
    fire:
      labels: ["Smoke detector, smoke alarm", "Fire alarm"]
      threshold: 0.5
    distress:
      labels: ["Screaming", "Shout", "Yell"]
      threshold: 0.5
  # 4.5 s: a thud on a window boundary is heard by windows spanning 4 s (measured:
  # with 3 s, 2 of 10 live falls were reported twice).
  debounce_s: 4.5
