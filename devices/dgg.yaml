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
