# Three orthogonal flywheel axes, a pair of thin rings per axis on opposite walls
# (paper, sections II-B and III). Total mass 0.271 + 6 x 0.102 = 0.883 kg.
# offset_m is not given by the paper; it is derived so that the own inertia per axis is the
# paper's I_t = 5.11e-3 kg m^2:
#   I_t = 1.882e-3 + 2 x 0.285e-3 + 4 x (0.143e-3 + 0.102 d^2)  =>  d = 0.0715 m
concept: flywheels
name: flywheels
description: Three flywheel axes (six rings), section III parameters
params:
  frame:
    mass_kg: 0.271
    inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]
  ring:
    mass_kg: 0.102
    axial_inertia_kg_m2: 0.285e-3
    transverse_inertia_kg_m2: 0.143e-3
    offset_m: 0.0715
# Candidate motors (igen sweep reports their margins): the EC 45 flat 70 W of the prototype's
# flywheels, in direct drive, one per axis.
motors:
  wheel_x: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}
  wheel_y: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}
  wheel_z: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}

tuning:
  # written by igen tune 0.1.0: scenario paper-fig3, inertia explicit, wheels 500 rpm; see README, igen tune
  loop_rate_hz: 1000.0
  sensing_delay_ms: 1.0
  scenario: "paper-fig3"
  inertia_band_hz: [0.001, 25.55226811]
  wheel_speed_rpm: 500.0
  motors:
    wheel_x:
      drive: "current"
      controller:
        kp: 2.339391477
        ki: 1.840461481
        kd: 0.5041448333
        derivative_filter_s: 0.00345404787
        sample_time_s: 0.001
        output_limit: 6.0
        output_unit: "A"
        torque_per_output_Nm: 0.0369
      margins:
        gain_margin_db: 26.5810865
        phase_margin_deg: 71.86859472
        crossover_hz: 5.119756074
        bandwidth_hz: 7.051182075
    wheel_y:
      drive: "current"
      controller:
        kp: 2.339391477
        ki: 1.840461481
        kd: 0.5041448333
        derivative_filter_s: 0.00345404787
        sample_time_s: 0.001
        output_limit: 6.0
        output_unit: "A"
        torque_per_output_Nm: 0.0369
      margins:
        gain_margin_db: 26.5810865
        phase_margin_deg: 71.86859472
        crossover_hz: 5.119756074
        bandwidth_hz: 7.051182075
    wheel_z:
      drive: "current"
      controller:
        kp: 2.339391477
        ki: 1.840461481
        kd: 0.5041448333
        derivative_filter_s: 0.00345404787
        sample_time_s: 0.001
        output_limit: 6.0
        output_unit: "A"
        torque_per_output_Nm: 0.0369
      margins:
        gain_margin_db: 26.5810865
        phase_margin_deg: 71.86859472
        crossover_hz: 5.119756074
        bandwidth_hz: 7.051182075
