"""Layer 2, the loop: scenarios, references, the closed loop and the controllers that plug
into it (:mod:`wmr_sym.loop.controllers`). Imports only :mod:`wmr_sym.model`."""
