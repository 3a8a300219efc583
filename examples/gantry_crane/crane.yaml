# A user's rig on the virtual lab: record runs of rig.py's true plant, then identify it.
#   pendid record crane.yaml --out data
#   pendid identify crane.yaml --out results/identify
name: "gantry crane (user rig rig.py): identification"
model: rig.py                     # a Python file beside this config; its build() returns the PlantModel
preset: datasheet                 # the identification starts from the datasheet values
parameters:
  M: {free: true}
  l: {free: true}
  B: {free: true}
  Bp: {free: true}
identify: {estimate_initial_state: [x, phi]}
runs:
  - {name: train, file: data/train.csv, role: train, initial_state: {x_dot: 0.0, phi_dot: 0.0}, inputs: {u: u}, outputs: {x: x, phi: phi}}
  - {name: validation, file: data/validation.csv, role: validation, initial_state: {x_dot: 0.0, phi_dot: 0.0}, inputs: {u: u}, outputs: {x: x, phi: phi}}
record:
  seed: 7
  dt: 0.01
  truth:
    parameters: {M: 118.0, l: 1.05, B: 240.0, Bp: 2.0}   # the "real" crane, which the datasheet gets wrong
  integration: {method: rk4, substeps: 10}
  sensors:
    x: {resolution: 1.0e-5, noise_std: 2.0e-5}
    phi: {counts_per_rev: 4096, noise_std: 0.001}
  runs:
    train:
      description: "force pulses and a PRBS, load hanging at rest"
      duration: 8.0
      inputs:
        u:
          - {type: pulses, times: [0.5, 3.0, 5.5], amplitudes: [6.0, -8.0, 5.0], width: 0.6}
          - {type: prbs, amplitude: 1.5, clock: 0.1, order: 7}
    validation:
      description: "other pulses and PRBS"
      duration: 6.0
      inputs:
        u:
          - {type: pulses, times: [0.5, 3.0], amplitudes: [-7.0, 6.0], width: 0.5}
          - {type: prbs, amplitude: 1.0, clock: 0.08, order: 6}
