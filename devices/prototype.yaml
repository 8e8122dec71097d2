# The paper's prototype (section IV): DGG with offset centres of mass and two flywheel halves,
# each on its own EC 45 flat motor (4 motors).
#
# From the paper: total mass 1.392 kg; gimbal 1 0.199 kg; gimbal 2 0.124 kg; flywheels 0.189 kg
# combined (two identical stainless-steel annuli); body 23.85 x 22.2 x 14.4 cm; motor 1 lumped
# into the frame, motors 2-4 into the inner gimbal (section IV-B).
#
# ESTIMATES (the paper does not give them), marked "estimate" below:
# - motor masses: RE-max 24 + GP 22 C ~0.100 kg, EC 45 flat 70 W ~0.141 kg (maxon catalogue
#   order of magnitude); so gimbal 2 = 0.124 + 0.100 + 2 x 0.141 = 0.506 kg and the frame takes
#   the rest: 1.392 - 0.199 - 0.506 - 0.189 = 0.498 kg (structure, motor 1, IMU, wiring).
# - inertias: boxes and rings of the stated sizes (frame as a 23.85 x 22.2 x 14.4 cm shell);
#   flywheel annulus r = 30..45 mm, 8 mm thick, plus the EC 45 flat rotor on the spin axis.
# - centre-of-mass offsets: a few millimetres, as a 3D-printed assembly has.
concept: offset_mass
name: prototype
description: Section IV prototype, DGG with offset centres of mass, 4 motors (estimates marked)
params:
  frame:
    mass_kg: 0.498                                  # 1.392 minus the other bodies
    inertia_kg_m2: [4.0e-3, 4.5e-3, 6.0e-3]         # estimate
    com_m: [0.0, 0.0, -0.006]                       # estimate
  gimbal1:
    mass_kg: 0.199                                  # paper
    inertia_kg_m2: [2.0e-3, 1.2e-3, 1.0e-3]         # estimate
    com_m: [0.0, 0.0, 0.004]                        # estimate
  gimbal2:
    mass_kg: 0.506                                  # paper 0.124 + motors 2-4 (estimate)
    inertia_kg_m2: [1.2e-3, 1.0e-3, 0.7e-3]         # estimate
    com_m: [0.002, 0.0, -0.003]                     # estimate
  flywheels:
    - mass_kg: 0.0945                               # paper: 0.189 combined
      inertia_kg_m2: [8.0e-5, 8.0e-5, 1.56e-4]      # estimate
      com_m: [0.0, 0.0, 0.018]                      # estimate
    - mass_kg: 0.0945
      inertia_kg_m2: [8.0e-5, 8.0e-5, 1.56e-4]
      com_m: [0.0, 0.0, -0.018]
  coupled: false
# Section IV-A: gimbals on RE-max 24 + GP 22 C 29:1, flywheels on EC 45 flat in direct drive.
# current_limit_A and range_deg are estimates of the bench's current source and cable travel.
motors:
  gimbal1: {motor: maxon-remax24-11w-24v, gearhead: maxon-gp22c-29, current_limit_A: 1.0, range_deg: 90}
  gimbal2: {motor: maxon-remax24-11w-24v, gearhead: maxon-gp22c-29, current_limit_A: 1.0, range_deg: 60}
  flywheel1: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}
  flywheel2: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}

tuning:
  # written by igen tune 0.1.0: scenario paper-fig3, inertia explicit, wheels 500 rpm; see README, igen tune
  loop_rate_hz: 1000.0
  sensing_delay_ms: 1.0
  scenario: "paper-fig3"
  inertia_band_hz: [0.001, 26.11362758]
  wheel_speed_rpm: 500.0
  motors:
    gimbal1:
      drive: "current"
      controller:
        kp: 1.818459464
        ki: 1.684427723
        kd: 0.3328366291
        derivative_filter_s: 0.002933617078
        sample_time_s: 0.001
        output_limit: 1.0
        output_unit: "A"
        torque_per_output_Nm: 0.429461
      margins:
        gain_margin_db: 24.4753506
        phase_margin_deg: 70.95027933
        crossover_hz: 6.544598719
        bandwidth_hz: 9.275368757
    gimbal2:
      drive: "current"
      controller:
        kp: 0.7746310048
        ki: 0.7175358952
        kd: 0.1417824139
        derivative_filter_s: 0.002933617078
        sample_time_s: 0.001
        output_limit: 1.0
        output_unit: "A"
        torque_per_output_Nm: 0.429461
      margins:
        gain_margin_db: 25.21097895
        phase_margin_deg: 71.21946659
        crossover_hz: 6.028013231
        bandwidth_hz: 8.444947727
    flywheel1:
      drive: "current"
      controller:
        kp: 0.9600104233
        ki: 0.8892517007
        kd: 0.1757128159
        derivative_filter_s: 0.002933617078
        sample_time_s: 0.001
        output_limit: 6.0
        output_unit: "A"
        torque_per_output_Nm: 0.0369
      margins:
        gain_margin_db: 25.21097895
        phase_margin_deg: 71.21946659
        crossover_hz: 6.028013231
        bandwidth_hz: 8.444947727
    flywheel2:
      drive: "current"
      controller:
        kp: 0.9600104233
        ki: 0.8892517007
        kd: 0.1757128159
        derivative_filter_s: 0.002933617078
        sample_time_s: 0.001
        output_limit: 6.0
        output_unit: "A"
        torque_per_output_Nm: 0.0369
      margins:
        gain_margin_db: 25.21097895
        phase_margin_deg: 71.21946659
        crossover_hz: 6.028013231
        bandwidth_hz: 8.444947727
