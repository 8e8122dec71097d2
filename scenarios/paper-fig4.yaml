# The paper's section III motor-requirement sweep (Fig. 4): the Fig. 3 motion (rotation about
# [2, 1, -2] by 60 deg sin(2 pi 0.4 t), wheels at 500 rpm, 2.5 s), rendered inertia
# I_a = k I_t for k = 0:10:0.5 with I_t = 5.11e-3 kg m^2 (the flywheel concept's own inertia).
#
#   igen sweep dgg flywheels --scenario scenarios/paper-fig4.yaml --plot
#
# The sweep: section gives igen sweep's --ratios and --basis (options still override it).
# Tolerances: rtol 1e-8 / atol 1e-10 instead of Fig. 3's 1e-10 / 1e-12: measured on both concepts,
# the peaks change by less than 1e-7 relative (benchmarks/bench_sweep.py) and the DGG runs need
# ~40 % fewer right-hand-side evaluations.
name: paper-fig4
description: Section III, Fig. 4 - motor requirements against I_a / I_t along eq. (9)
motion:
  type: sine
  axis: [2, 1, -2]
  amplitude_deg: 60
  frequency_hz: 0.4
wheel_speed_rpm: 500
duration_s: 2.5
rate_hz: 1000
integrator:
  method: DOP853
  rtol: 1.0e-8
  atol: 1.0e-10
sweep:
  ratios: "0:10:0.5"
  basis_kg_m2: 5.11e-3
