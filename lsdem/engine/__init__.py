"""The DEM engine: scenes, the state, contact laws and the contact loop, broad phase, integration,
energy ledger, time step, pre-flight checks, the error model and outputs."""
