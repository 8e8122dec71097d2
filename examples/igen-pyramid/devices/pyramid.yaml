# A device built by the example plugin: `igen simulate examples/igen-pyramid/devices/pyramid.yaml`
concept: pyramid
name: pyramid
description: three 0.1 kg wheels on orthogonal axes, corner up
params:
  frame: {mass_kg: 0.4, inertia_kg_m2: [1.5e-3, 1.5e-3, 1.5e-3]}
  wheel: {mass_kg: 0.1, axial_inertia_kg_m2: 2.9e-4, transverse_inertia_kg_m2: 1.5e-4}
  tilt_deg: 54.7356
  offset_m: 0.05
