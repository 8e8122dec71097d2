"""Control: the one PID, the washout, the Omega estimator and the loop design (numerics ring).

One module per concern (``docs/architecture.md``):

* :mod:`.pid` -- the discrete PID (gains, transfer function, the one compiled step);
* :mod:`.washout` -- the washout high-pass and its restoring term (paper, section V);
* :mod:`.washout_design` -- cutoff search and the rendered inertia's frequency response;
* :mod:`.estimator` -- gyro bias and the Omega / dOmega/dt estimator;
* :mod:`.plant` -- motor position plants;
* :mod:`.loop_design` -- plant discretization, margins, loop simulation, optimiser.

``control`` imports the model and base rings only (never ``sim``, ``bench``, ``report``, ``commands``).
"""
