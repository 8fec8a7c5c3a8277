# A small random design across plants, RTA on/off, lab noise and start offsets (YAML).
#   python evaluate.py sweep examples/sweep_small.yaml --out results/sweep_small.csv
name: small-random
scenario: exp2
seed: 1
replicates: 2
design: random
samples: 64
factors:
  plant: [sim, cps]
  rta: [true, false]
  g0: {min: 0.05, max: 0.3}
  gamma3: {min: 10000.0, max: 10000000.0, log: true}
  mocap_noise_std: [0.00015, 0.0005]
  start_offset_z: {min: -30, max: 30}
