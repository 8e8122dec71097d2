# The paper's section III scenario (Fig. 3): rotation about [2, 1, -2] by
# a(t) = 60 deg sin(2 pi 0.4 t), I_a = 6.62e-3 kg m^2 per axis (a solid cube of the same size with
# twice the devices' mass), every flywheel motor at 500 rpm initially, 2.5 s.
name: paper-fig3
description: Section III, Fig. 3 - rendering 6.62e-3 kg m^2 along eq. (9)
motion:
  type: sine
  axis: [2, 1, -2]
  amplitude_deg: 60
  frequency_hz: 0.4
inertia_kg_m2: 6.62e-3
wheel_speed_rpm: 500
duration_s: 2.5
rate_hz: 1000
integrator:
  method: DOP853
  rtol: 1.0e-10
  atol: 1.0e-12
