# Motor and gearhead catalogue (SI units; unit in every key name).
# Start: what the paper's prototype used (section IV-A). Values from maxon's catalogue pages as
# cited in `source`; the ones we could not confirm from a datasheet are listed under `estimates`.
motors:
  maxon-ec45flat-70w-24v:
    description: maxon EC 45 flat, 70 W, 24 V, brushless, Hall sensors (flywheels, direct drive)
    source: maxon catalogue, EC 45 flat 70 W, part 397172
    nominal_voltage_V: 24.0
    no_load_speed_rpm: 6110.0
    max_speed_rpm: 10000.0
    nominal_torque_Nm: 0.128          # max continuous torque
    stall_torque_Nm: 1.46
    nominal_current_A: 3.21
    torque_constant_Nm_per_A: 0.0369
    resistance_ohm: 0.608
    inductance_H: 0.463e-3
    rotor_inertia_kg_m2: 181.0e-7
    mass_kg: 0.141
    estimates: [max_speed_rpm]
  maxon-remax24-11w-24v:
    description: maxon RE-max 24, 11 W, 24 V, graphite brushes (gimbals)
    source: maxon catalogue, RE-max 24 11 W (24 V winding)
    nominal_voltage_V: 24.0
    no_load_speed_rpm: 8930.0
    max_speed_rpm: 11200.0
    nominal_torque_Nm: 0.0114
    stall_torque_Nm: 0.0330
    nominal_current_A: 0.57
    torque_constant_Nm_per_A: 0.0251
    resistance_ohm: 18.3
    inductance_H: 0.856e-3
    rotor_inertia_kg_m2: 4.37e-7
    mass_kg: 0.058
    estimates: [no_load_speed_rpm, max_speed_rpm, nominal_torque_Nm, stall_torque_Nm, nominal_current_A,
                torque_constant_Nm_per_A, resistance_ohm, inductance_H, rotor_inertia_kg_m2, mass_kg]
gearheads:
  maxon-gp22c-29:
    description: maxon GP 22 C planetary gearhead, 29:1, 3 stages
    source: maxon catalogue, GP 22 C
    ratio: 29.0
    efficiency: 0.59
    max_continuous_torque_Nm: 0.5
    max_intermittent_torque_Nm: 0.75
    max_input_speed_rpm: 6000.0
    inertia_kg_m2: 0.5e-7
    mass_kg: 0.055
    estimates: [efficiency, max_continuous_torque_Nm, max_intermittent_torque_Nm, inertia_kg_m2, mass_kg]
