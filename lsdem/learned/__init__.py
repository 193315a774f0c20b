"""The learned contact gate: a trained surrogate (plain arrays, no torch) evaluated by a Numba kernel
and the gate that uses it before the exact narrow phase."""
