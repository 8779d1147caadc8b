# The research's ablation tables from one sweep (run: home-emergency sweep config/sweeps/ablations.yaml):
# the inference without P(a_dir|r) and without P(a_l|r), periodic falls (a fallen
# person who keeps calling), and extra noise on the given activity heatmap.
out: out/sweep-ablations
executor: local          # dask-local, or tcp://HOST:PORT of a Dask scheduler
workers: 2
episodes: {generate: 1152, seed: 0}
grid:
  - {inference: [paper, no-direction, no-label], agents: [ours]}
  - {periodic_falls: [true], inference: [paper], agents: [ours]}
  # the given sigma 0.05 plus an extra 0.05, 0.15 or 1.0
  - {heatmap_sigma: [0.10, 0.20, 1.05], inference: [paper], agents: [ours]}
