"""Layer 4, runs: :func:`~wmr_sym.run.sim.simulate` and its :class:`~wmr_sym.run.results.SimResult`,
the figures of a result, the batch and the sweeps. Imports the layers below only."""
