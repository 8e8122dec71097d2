# The paper's DGG (devices/dgg.yaml) written out as a general tree: the same device through the
# generic "tree" concept. Any other arrangement (an oblique wheel, a third gimbal, geared or
# coupled joints) is written the same way.
concept: tree
name: dgg-tree
description: The section III DGG written out body by body (concept tree)
params:
  bodies:
    - name: frame
      mass_kg: 0.271
      inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]
    - {name: gimbal1, parent: frame, axis: [1, 0, 0], motor: gimbal1, mass_kg: 0.0, inertia_kg_m2: [0, 0, 0]}
    - {name: gimbal2, parent: gimbal1, axis: [0, 1, 0], motor: gimbal2, mass_kg: 0.0, inertia_kg_m2: [0, 0, 0]}
    - name: flywheel
      parent: gimbal2
      axis: [0, 0, 1]
      motor: flywheel
      mass_kg: 0.204
      inertia_kg_m2: [0.286e-3, 0.286e-3, 0.570e-3]
  wheels: [flywheel]
