"""Sampling defaults, in one place for the library, the CLI and the studio (importing this needs no torch)."""

# DDIM steps of generation, and of an edit's inversion and sampling, and where they lie (diffusers'
# timestep_spacing; keytween.sampling.TIMESTEP_SPACINGS). 25 trailing steps (the first from pure noise)
# follow the caption better than 50 leading ones (the default until session 10) and meet real keys as
# closely, in half the time (docs/performance.md, "Default steps").
DEFAULT_STEPS = 25
DEFAULT_SPACING = "trailing"
GENERATE_GUIDANCE = 2.5  # classifier-free guidance weight of generation (as MDM's)
EDIT_GUIDANCE = 1.0  # of editing: 1.0 is the conditional model alone, so inversion and sampling agree
PRECISIONS: tuple[str, ...] = ("float32", "bfloat16")  # of the network's arithmetic (MotionGenerator's precision)
