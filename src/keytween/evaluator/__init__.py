"""The learned evaluator of the benchmark (docs/evaluation.md, "Metrics (columns)"): TMR-style contrastive text and
motion encoders. (The benchmark itself is keytween.evaluation; the metric functions keytween.metrics.)

Both encoders map into one L2-normalised latent space, trained with TMR's symmetric InfoNCE. FID,
R-precision, MM-Dist and diversity (keytween.metrics) and SS Similarity (here) are measured on its
embeddings.

Motion side. World joints (frames, 22, 3) in metres, Y up, the ground at y = 0, are resampled to the
evaluator's fps, placed as HumanML3D places a clip (frame 0's root at x = z = 0, facing +Z; heights
kept, so a clip floating above the ground stays floating) and turned into HumanML3D's relative-layout
features. The 4 foot-contact channels are left out, as in T2M's evaluators: they are thresholds of
the foot velocities, which are already channels, and a threshold would make the embedding jump when
a generated foot moves by a hair. The other 259 channels are normalised with a per-channel mean and
a per-group std (HumanML3D's convention) fitted on the training split. A linear layer, two stride-2
convolutions (4x fewer tokens, as T2M's movement encoder) and a Transformer with a CLS token give the
latent; padding is masked at every stage, so a clip's embedding does not depend on its batch.

Text side. The frozen MiniLM token features (keytween.text), a linear layer and a Transformer with a
CLS token. Training encodes each unique caption once, through keytween.training's text table and its
cache file.

Negatives. The built-in corpus repeats templated captions across clips, so, as TMR, a pair in a batch
is no negative when the two captions are the same text (ignoring case and a final full stop), when
their MiniLM sentence vectors have a cosine above `similarity_threshold` (0.8), or when both come from
the same clip.

Segments. SS Similarity embeds the stretches between adjacent keyframes, some of which are a few
frames long. A segment shorter than MIN_SEGMENT_SECONDS is widened symmetrically about its middle to
that length (shifted inwards at a clip end; the whole clip when the clip is shorter), and training
mixes random crops of at least that length with whole clips, so such windows embed like the motions
the encoder has seen.

An evaluator folder holds config.json (the EvaluatorConfig and the SHA-256 of the other two files),
evaluator.safetensors (both encoders) and normalizer.safetensors; each file is written to a temporary
name and renamed into place, config last. Nothing is pickled.

The package: `config` (settings, file names, shipped evaluators), `encoders`, `inputs` (feature rows,
normalizer, padding), `model` (`Evaluator`: files and embeddings), `similarity` (SS Similarity, the
retrieval check), `training`.
"""

from keytween.evaluator.config import (
    CONFIG_FILE,
    FEATURE_GROUPS,
    FORMAT_VERSION,
    METRICS_FILE,
    MIN_MOTION_FRAMES,
    MIN_SEGMENT_SECONDS,
    NORMALIZER_FILE,
    SHIPPED_EVALUATORS,
    WEIGHTS_FILE,
    EvaluatorConfig,
    default_evaluator_path,
)
from keytween.evaluator.encoders import CaptionEncoder, MotionEncoder
from keytween.evaluator.inputs import item_rows, joints_rows
from keytween.evaluator.model import Evaluator
from keytween.evaluator.similarity import RetrievalCheck, first_captions, retrieval_check, segment_bounds, ss_similarity
from keytween.evaluator.training import EvaluatorTrainResult, contrastive_loss, false_negatives, train_evaluator

__all__ = [
    "CONFIG_FILE",
    "FEATURE_GROUPS",
    "FORMAT_VERSION",
    "METRICS_FILE",
    "MIN_MOTION_FRAMES",
    "MIN_SEGMENT_SECONDS",
    "NORMALIZER_FILE",
    "SHIPPED_EVALUATORS",
    "WEIGHTS_FILE",
    "CaptionEncoder",
    "Evaluator",
    "EvaluatorConfig",
    "EvaluatorTrainResult",
    "MotionEncoder",
    "RetrievalCheck",
    "contrastive_loss",
    "default_evaluator_path",
    "false_negatives",
    "first_captions",
    "item_rows",
    "joints_rows",
    "retrieval_check",
    "segment_bounds",
    "ss_similarity",
    "train_evaluator",
]
