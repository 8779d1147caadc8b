# HomeEmergency robot configuration. Every key is optional; the values here are
# the defaults. A wrong key or value stops the program at start with a message
# naming this file and the key.

robot:
  robot_id: robot
  radius: 0.25            # m, the disc the planner keeps clear
  map_resolution: 0.05    # m per cell of the occupancy and room maps
  state_dir: ~/.local/state/home-emergency   # map, P-DSG, routine history, alert outbox ($STATE_DIRECTORY wins)
  backend: robot          # `run`: robot (base driver + live sensors, no simulator) | sim

tree:
  tick_hz: 20.0
  skill_timeout_s: 30.0   # a goal taking longer fails with TIMEOUT
  setup_timeout_s: 5.0    # a skill not alive by then fails setup loudly
  leg_steps: 12           # steps driven between looks (verification while moving)
  scan_leg_deg: 45.0      # a 360° scan looks every this many degrees
  listen_every_legs: 3    # listen again while searching (alarms, calls for help)
  confirm_mode: sequential  # sequential (a sequential test, measured best) | count (agreeing views in a row)
  confirm_views: 4        # count: agreeing positive views, from different viewpoints, before alerting
  confirm_turn_deg: 15.0
  navigate_retries: 2     # back off and replan this often before skipping a room
  skill_retries: 1
  health_expiry_s: 6.0    # a component's health state is forgotten this long after it arrived

inference:
  preset: default         # default (= object-views, measured best) | paper | no-direction | no-label | soft-direction | coverage | expected-time | all | expected-steps | partial-scan | glimpses | search | object-views
  options: {}             # override any field of the preset, e.g. {step_threshold_deg: 30}

navigation:
  planner: RRTConnect     # RRTConnect | RRTstar | PRM | KPIECE1
  plan_iterations: 20000  # per plan: bounded by iterations, never wall time (deterministic)
  clearance_margin: 0.05  # m added to the robot radius when planning
  seed: 1

verify:
  backend: sim            # sim (the simulator's verifier) | vlm (an OpenAI-compatible endpoint)
  timeout_s: 20.0

vlm:
  base_url: http://127.0.0.1:8080
  model: llava-v1.6-mistral-7b
  timeout_s: 20.0
  retries: 2

alert:
  resend_s: 5.0           # unacknowledged alerts are published again this often
  include_image: true

perception:
  classifier:
    backend: detectors    # detectors (no weights) | learned (shipped model, numpy) | cnn | whisper_at
    # keywords: ["help", "help me", "somebody help", "call an ambulance", "i've fallen"]  # pocketsphinx
  direction:
    method: privileged    # privileged (sim pseudo-truth) | loudest_mic | gcc_phat | srp_phat | none

# The robot composition (robot.backend: robot). docs/robot-driver.md has the details.
microphone:
  device: null            # PortAudio name/index; null = the default input; "wav:FILE" plays a file
  rate: 16000
  channels: 4

camera:
  device: 0               # V4L2 index, device path, stream URL or video file
  fps: 5.0
  hfov_deg: 69.0

follower:                 # pure pursuit along the planned path (continuous base)
  lookahead_m: 0.45
  max_linear: 0.4         # m/s (the base's own limit also applies)
  max_angular: 1.5        # rad/s

routine:                  # what the robot learns of the person's whereabouts
  min_sightings: 20       # the learned heatmap replaces the given one from this many sightings
  retention_days: 90.0    # older observations are deleted (0 = keep); `home-emergency forget` deletes now
