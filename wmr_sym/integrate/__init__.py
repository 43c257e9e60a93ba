"""Layer 3, integration: RODAS4 in CasADi SX, the compiled libraries and runners, the
wording of integrator failures. Imports the loop and model layers only."""
