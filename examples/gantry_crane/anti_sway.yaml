# NMPC on the crane: the load released 0.3 rad from hanging is brought to rest (pendid swingup's machinery,
# from equilibrium rest back to rest).  No GIF: pendid draws only the built-in rigs.
#   pendid swingup anti_sway.yaml --out results/anti_sway
name: "gantry crane (user rig rig.py): anti-sway NMPC"
model: rig.py
preset: datasheet
runs:
  - {name: nmpc, file: nmpc.csv, inputs: {u: u}, outputs: {x: x, phi: phi}}
swingup:
  duration: 5.0
  dt: 0.01
  start: rest
  initial_state: {phi: 0.3}
  target: rest
  angles: [phi]
  tolerance: 0.05
  hold: 1.0
  animation: false
  input_limit: 10.0
  plant:
    preset: datasheet
    integration: {method: rk4, substeps: 4}
    sensors:
      x: {resolution: 1.0e-5}
      phi: {counts_per_rev: 4096}
  observer: {type: true_state}
  controllers:
    nmpc:
      dt: 0.1
      horizon: 15
      substeps: 4
      weights: {x: 1.0, phi: 10.0, x_dot: 0.1, phi_dot: 0.1, u: 0.01}
      terminal: {type: lqr}
      solver: {type: ipopt, max_iter: 50}
