"""Sampling defaults, in one place for the library, the CLI and the studio (importing this needs no torch)."""

# DDIM steps of generation, and of an edit's inversion and sampling, and where they lie (diffusers'
# timestep_spacing; keytween.sampling.TIMESTEP_SPACINGS). 25 trailing steps (the first from pure noise)
# follow the caption better than 50 leading ones (the default until session 10) and meet real keys as
# closely, in half the time (docs/performance.md, "Default steps").
DEFAULT_STEPS = 25
DEFAULT_SPACING = "trailing"
GENERATE_GUIDANCE = 2.5  # classifier-free guidance weight of generation (as MDM's)
EDIT_GUIDANCE = 1.0  # of editing: 1.0 is the conditional model alone, so inversion and sampling agree
# Edits (keytween.pipeline.edit_plan): local (the skeleton solve bends the source to changed keys; the
# network re-samples only where a new text applies), resample (the network re-samples around changed keys
# too), inversion (the paper's: the whole clip inverted and re-sampled); and the seconds either side of a
# changed key over which the change reaches.
EDIT_MODES = ("local", "resample", "inversion")
DEFAULT_EDIT_MODE = "local"
DEFAULT_WINDOW = 0.75
PRECISIONS: tuple[str, ...] = ("float32", "bfloat16")  # of the network's arithmetic (MotionGenerator's precision)
