# Double gimbal gyroscope, the paper's section III simulation parameters.
# Gimbals neglected (massless), as in the paper's comparison with the flywheel concept.
# Total mass 0.475 kg; own inertia at home diag(2.168, 2.168, 2.452)e-3 kg m^2.
concept: dgg
name: dgg
description: Double gimbal gyroscope, section III parameters (gimbals neglected)
params:
  frame:                       # 15 cm aluminium box, six 2 mm walls
    mass_kg: 0.271
    inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]
  flywheel:                    # same inertia as two rings of the flywheel concept
    mass_kg: 0.204
    inertia_kg_m2: [0.286e-3, 0.286e-3, 0.570e-3]
# Candidate motors, to size against (igen sweep reports their margins): the prototype's choice
# (section IV-A) - gimbals on RE-max 24 + GP 22 C 29:1, the flywheel on an EC 45 flat in direct
# drive. No range_deg: this concept model assumes slip rings (section V), unlimited gimbal travel.
motors:
  gimbal1: {motor: maxon-remax24-11w-24v, gearhead: maxon-gp22c-29, current_limit_A: 1.0}
  gimbal2: {motor: maxon-remax24-11w-24v, gearhead: maxon-gp22c-29, current_limit_A: 1.0}
  flywheel: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}

tuning:
  # written by igen tune 0.1.0: scenario paper-fig3, inertia explicit, wheels 500 rpm; see README, igen tune
  loop_rate_hz: 1000.0
  sensing_delay_ms: 1.0
  scenario: "paper-fig3"
  inertia_band_hz: [0.001, 12.47336673]
  wheel_speed_rpm: 500.0
  motors:
    gimbal1:
      drive: "current"
      controller:
        kp: 1.21680055
        ki: 2.166046928
        kd: 0.1158903247
        derivative_filter_s: 0.001526524283
        sample_time_s: 0.001
        output_limit: 1.0
        output_unit: "A"
        torque_per_output_Nm: 0.429461
      margins:
        gain_margin_db: 19.75291295
        phase_margin_deg: 67.25069208
        crossover_hz: 11.58440959
        bandwidth_hz: 17.88424941
    gimbal2:
      drive: "current"
      controller:
        kp: 1.21680055
        ki: 2.166046928
        kd: 0.1158903247
        derivative_filter_s: 0.001526524283
        sample_time_s: 0.001
        output_limit: 1.0
        output_unit: "A"
        torque_per_output_Nm: 0.429461
      margins:
        gain_margin_db: 19.75291295
        phase_margin_deg: 67.25069208
        crossover_hz: 11.58440959
        bandwidth_hz: 17.88424941
    flywheel:
      drive: "current"
      controller:
        kp: 11.97371653
        ki: 21.31461225
        kd: 1.140398808
        derivative_filter_s: 0.001526524283
        sample_time_s: 0.001
        output_limit: 6.0
        output_unit: "A"
        torque_per_output_Nm: 0.0369
      margins:
        gain_margin_db: 19.75291295
        phase_margin_deg: 67.25069208
        crossover_hz: 11.58440959
        bandwidth_hz: 17.88424941
  schedule:
    '2000':
      gimbal1:
        drive: "current"
        controller:
          kp: 4.494398655
          ki: 15.37516425
          kd: 0.2227407442
          derivative_filter_s: 0.0007943355678
          sample_time_s: 0.001
          output_limit: 1.0
          output_unit: "A"
          torque_per_output_Nm: 0.429461
        margins:
          gain_margin_db: 14.27099528
          phase_margin_deg: 59.63495866
          crossover_hz: 22.2624834
          bandwidth_hz: 41.59859752
      gimbal2:
        drive: "current"
        controller:
          kp: 4.494398655
          ki: 15.37516425
          kd: 0.2227407442
          derivative_filter_s: 0.0007943355678
          sample_time_s: 0.001
          output_limit: 1.0
          output_unit: "A"
          torque_per_output_Nm: 0.429461
        margins:
          gain_margin_db: 14.27099528
          phase_margin_deg: 59.63495866
          crossover_hz: 22.2624834
          bandwidth_hz: 41.59859752
      flywheel:
        drive: "current"
        controller:
          kp: 44.22635695
          ki: 151.2966593
          kd: 2.191841982
          derivative_filter_s: 0.0007943355678
          sample_time_s: 0.001
          output_limit: 6.0
          output_unit: "A"
          torque_per_output_Nm: 0.0369
        margins:
          gain_margin_db: 14.27099528
          phase_margin_deg: 59.63495866
          crossover_hz: 22.2624834
          bandwidth_hz: 41.59859752
