"""Layer 1, the model: the generated CasADi functions of each robot (loader, manifest,
signatures, parameters), the trig rewrite of compiled steps, and the checks of what a user
hands in (paths, seeds, addresses). Imports nothing else of wmr_sym."""
