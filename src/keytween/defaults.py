"""Sampling defaults, in one place for the library, the CLI and the studio (importing this needs no torch)."""

DEFAULT_STEPS = 50  # DDIM steps of generation, and of an edit's inversion and sampling
GENERATE_GUIDANCE = 2.5  # classifier-free guidance weight of generation (as MDM's)
EDIT_GUIDANCE = 1.0  # of editing: 1.0 is the conditional model alone, so inversion and sampling agree
