# pendid record: the true plant of these runs (identification never reads this file)
pendid_version: 0.1.0
config: configs/record_furuta_srv02.yaml
config_sha256: f7191feb4209cd41d684359e0b2e6b837bbb744a28f60690773201d88a926710
model: furuta
preset: srv02_seed002_nominal
effects:
- name: coulomb_friction:arm
  values:
    Fc_arm: 0.02
parameter_overrides:
  Rm: 2.3834
  kt: 0.0074
  km: 0.0085
  eta_g: 0.9339
  eta_m: 0.7077
  Br: 0.0021
  Bp: 0.0004
parameters:
  Rm: 2.3834
  kt: 0.0074
  km: 0.0085
  Kg: 70.0
  eta_g: 0.9339
  eta_m: 0.7077
  mp: 0.127
  lp: 0.156
  r: 0.216
  Jp: 0.0012
  Jarm: 0.000998
  Br: 0.0021
  Bp: 0.0004
  Fc_arm: 0.02
  v_eps_Fc_arm: 0.01
parameter_units:
  Rm: ohm
  kt: N m/A
  km: V s/rad
  Kg: '1'
  eta_g: '1'
  eta_m: '1'
  mp: kg
  lp: m
  r: m
  Jp: kg m^2
  Jarm: kg m^2
  Br: N m s/rad
  Bp: N m s/rad
  Fc_arm: N m
  v_eps_Fc_arm: rad/s
states:
- theta
- alpha
- theta_dot
- alpha_dot
seed: 2002
dt: 0.002
time_jitter: 0.0
integration:
  method: rk4
  substeps: 20
sensors:
  theta:
    counts_per_rev: 4096
    quantisation_step: 0.0015339807878856412
    noise_std: 0.0
    unit: rad
  alpha:
    counts_per_rev: 4096
    quantisation_step: 0.0015339807878856412
    noise_std: 0.0
    unit: rad
controller: null
runs:
  train_pulses:
    file: train_pulses.csv
    role: train
    samples: 5001
    duration: 10.0
    closed_loop: false
    initial_state:
      theta: 0.0
      alpha: 3.141592653589793
      theta_dot: 0.0
      alpha_dot: 0.0
    columns:
    - t
    - V
    - theta
    - alpha
  validation_pulse:
    file: validation_pulse.csv
    role: validation
    samples: 3001
    duration: 6.0
    closed_loop: false
    initial_state:
      theta: 0.0
      alpha: 3.141592653589793
      theta_dot: 0.0
      alpha_dot: 0.0
    columns:
    - t
    - V
    - theta
    - alpha
  chirp:
    file: chirp.csv
    role: validation
    samples: 10501
    duration: 21.0
    closed_loop: false
    initial_state:
      theta: 0.0
      alpha: 3.141592653589793
      theta_dot: 0.0
      alpha_dot: 0.0
    columns:
    - t
    - V
    - theta
    - alpha
