import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from keytween.errors import InputError
from keytween.model import Conditions, ModelConfig, MotionUNet, interpolate_keys

SMALL = dict(
    channels=32,
    channel_mults=(1, 2),
    keyframe_dim=16,
    cond_dim=32,
    heads=2,
    keyframe_layers=1,
    text_dim=8,
    attention_levels=(0, 1),
)


def conditions(batch=2, frames=16, tokens=3, drop=False):
    mask = torch.zeros(batch, frames, 263)
    mask[:, 0, :67] = 1
    return Conditions(
        keyframes=torch.randn(batch, frames, 263) * mask,
        keyframe_mask=mask,
        text_tokens=torch.randn(batch, tokens, 8),
        text_mask=torch.ones(batch, tokens, dtype=torch.bool),
        frame_mask=torch.ones(batch, frames, dtype=torch.bool),
        drop_text=torch.full((batch,), drop),
    )


def test_forward_shape_and_length_rules():
    model = MotionUNet(ModelConfig(**SMALL))
    out = model(torch.randn(2, 16, 263), torch.tensor([0, 999]), conditions())
    assert out.shape == (2, 16, 263) and torch.isfinite(out).all()
    with pytest.raises(InputError, match="multiple of 2"):
        model(torch.randn(2, 15, 263), torch.tensor([0, 1]), conditions(frames=15))
    with pytest.raises(InputError, match="maximum"):
        MotionUNet(ModelConfig(**SMALL, max_frames=8))(torch.randn(2, 16, 263), torch.tensor([0, 1]), conditions())


def test_ablation_switches_change_modules_and_parameter_counts():
    full = MotionUNet(ModelConfig(**SMALL))
    local_only = MotionUNet(ModelConfig(**SMALL, global_guidance=False))
    global_only = MotionUNet(ModelConfig(**SMALL, local_guidance=False))
    neither = MotionUNet(ModelConfig(**SMALL, local_guidance=False, global_guidance=False))
    assert full.keyframe_encoder is not None and local_only.keyframe_encoder is None
    assert global_only.keyframe_mlp is not None and neither.keyframe_mlp is None
    encoder_size = sum(p.numel() for p in full.keyframe_encoder.parameters())
    assert full.num_parameters() - local_only.num_parameters() == encoder_size
    stem_extra = SMALL["keyframe_dim"] * SMALL["channels"] * 5  # the stem's extra input channels (kernel 5)
    assert full.num_parameters() - global_only.num_parameters() == stem_extra
    assert full.stem.in_channels == SMALL["channels"] + SMALL["keyframe_dim"]
    assert global_only.stem.in_channels == SMALL["channels"]


def test_keyframes_change_the_output_only_through_enabled_pathways():
    torch.manual_seed(0)
    x, t = torch.randn(2, 16, 263), torch.tensor([5, 500])
    with_keys = conditions()
    without = conditions()
    without.keyframes = with_keys.keyframes
    without.text_tokens = with_keys.text_tokens
    without.keyframe_mask = torch.zeros_like(with_keys.keyframe_mask)
    without.keyframes = torch.zeros_like(with_keys.keyframes)
    for config in (ModelConfig(**SMALL), ModelConfig(**SMALL, global_guidance=False)):
        model = MotionUNet(config).eval()
        assert not torch.allclose(model(x, t, with_keys), model(x, t, without))
    blind = MotionUNet(ModelConfig(**SMALL, local_guidance=False, global_guidance=False)).eval()
    assert torch.allclose(blind(x, t, with_keys), blind(x, t, without))


def test_dropped_text_ignores_the_caption():
    model = MotionUNet(ModelConfig(**SMALL)).eval()
    x, t = torch.randn(2, 16, 263), torch.tensor([5, 500])
    a, b = conditions(drop=True), conditions(drop=True)
    b.keyframes, b.keyframe_mask = a.keyframes, a.keyframe_mask
    assert torch.allclose(model(x, t, a), model(x, t, b), atol=1e-6)
    c = conditions(drop=False)
    c.keyframes, c.keyframe_mask = a.keyframes, a.keyframe_mask
    assert not torch.allclose(model(x, t, a), model(x, t, c))


def test_config_round_trip_and_unknown_keys():
    config = ModelConfig(**SMALL)
    assert ModelConfig.from_dict(config.to_dict()) == config
    with pytest.raises(InputError, match="unknown model settings"):
        ModelConfig.from_dict({**config.to_dict(), "depth": 3})


def test_the_keyframe_encoder_reads_only_constrained_frames():
    # Leaving unconstrained frames out of the Transformer gives what attending over every frame with the
    # others masked gives, for rows with many, few and no constrained frames.
    from keytween.model import KeyframeEncoder, sinusoidal_embedding

    config = ModelConfig(**SMALL)
    encoder = KeyframeEncoder(config).eval()
    embedding = torch.randn(3, 16, SMALL["keyframe_dim"])
    constrained = torch.zeros(3, 16, dtype=torch.bool)
    constrained[0, [0, 5, 15]] = True
    constrained[1, 3:] = True
    with torch.no_grad():
        fast = encoder(embedding, constrained)
        tokens = encoder.input(embedding) + sinusoidal_embedding(torch.arange(16), SMALL["cond_dim"])
        tokens = torch.cat([encoder.token.expand(3, -1, -1), tokens], dim=1)
        hidden = torch.cat([torch.zeros(3, 1, dtype=torch.bool), ~constrained], dim=1)
        every_frame = encoder.encoder(tokens, src_key_padding_mask=hidden)[:, 0]
    assert torch.allclose(fast, every_frame, atol=1e-5)


def test_encoded_conditions_can_be_reused():
    model = MotionUNet(ModelConfig(**SMALL)).eval()
    x, t, given = torch.randn(2, 16, 263), torch.tensor([5, 500]), conditions()
    encoding = model.encode(given)
    assert torch.equal(model(x, t, given), model.denoise(x, t, encoding))
    one_row = model.denoise(x[1:], t[1:], encoding.rows(slice(1, 2)))
    assert torch.allclose(one_row, model(x, t, given)[1:], atol=1e-5)


def test_keyframe_embedding_runs_the_mlp_on_keyed_frames_only():
    # Frames without constraints have the input 0, so MLP([K | m]) there is MLP(0): computing the MLP on
    # the keyed frames only gives the per-frame embedding of every frame; a keyed frame's embedding
    # depends on its own targets only.
    model = MotionUNet(ModelConfig(**SMALL)).eval()
    given = conditions(batch=3)
    given.keyframe_mask[1, 7, 100:] = 1
    given.keyframe_mask[2] = 0  # a row without keyframes
    given.keyframes = torch.randn(3, 16, 263) * given.keyframe_mask
    with torch.no_grad():
        every_frame = model.keyframe_mlp(torch.cat([given.keyframes * given.keyframe_mask, given.keyframe_mask], -1))
        keyed = model.embed_keyframes(given, given.keyed_frames())
    assert torch.allclose(keyed, every_frame, atol=1e-6)


def test_reused_text_encoding_gives_the_same_encoding():
    # A sampler re-encodes only the keyframe part when targets change and passes the text part back in.
    model = MotionUNet(ModelConfig(**SMALL)).eval()
    given = conditions()
    with torch.no_grad():
        first = model.encode(given)
        given.keyframes = given.keyframes + given.keyframe_mask  # new targets, same captions
        fresh, reused = model.encode(given), model.encode(given, first.text)
    assert torch.equal(fresh.tokens, reused.tokens) and torch.equal(fresh.padding, reused.padding)
    assert torch.equal(fresh.keyframe_embedding, reused.keyframe_embedding)
    assert not torch.equal(fresh.tokens, first.tokens)  # the keyframe token moved with the targets


# ----------------------------------------------------------------------------------- interpolation
@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 24))
def test_interpolate_keys_is_the_straight_line_between_each_channels_keys(seed: int, frames: int) -> None:
    """Per channel: the keys themselves at keyed frames, the straight line between neighbouring keys, and
    nothing (0, not covered) before a channel's first key or after its last."""
    generator = torch.Generator().manual_seed(seed)
    mask = (torch.rand(2, frames, 5, generator=generator) < 0.3).float()
    values = torch.randn(2, frames, 5, generator=generator) * mask
    interpolated, covered = interpolate_keys(values, mask)
    for b in range(2):
        for c in range(5):
            keyed = mask[b, :, c].nonzero().flatten().tolist()
            for n in range(frames):
                before = [k for k in keyed if k <= n]
                after = [k for k in keyed if k >= n]
                if not before or not after:
                    assert covered[b, n, c] == 0 and interpolated[b, n, c] == 0
                    continue
                low, high = before[-1], after[0]
                share = 0.0 if high == low else (n - low) / (high - low)
                expected = values[b, low, c] + share * (values[b, high, c] - values[b, low, c])
                assert covered[b, n, c] == 1
                assert interpolated[b, n, c] == pytest.approx(float(expected), abs=1e-5)


def test_an_interpolation_pathway_added_to_a_model_starts_as_that_model() -> None:
    """Fine-tuning with interpolation begins from the initial model's outputs exactly (the pathway's last
    layer and its output share start at zero), and once trained the keys' interpolation reaches the output."""
    torch.manual_seed(0)
    plain = MotionUNet(ModelConfig(**SMALL)).eval()
    upgraded = MotionUNet(ModelConfig(**SMALL, interpolation=True)).eval()
    missing, unexpected = upgraded.load_state_dict(plain.state_dict(), strict=False)
    assert unexpected == [] and missing and all(key.startswith("interpolation_") for key in missing)
    x, t = torch.randn(2, 16, 263), torch.tensor([5, 500])
    keyed = conditions()
    keyed.keyframe_mask[:, 15, :67] = 1
    keyed.keyframes = torch.randn(2, 16, 263) * keyed.keyframe_mask
    assert torch.equal(plain(x, t, keyed), upgraded(x, t, keyed))
    with torch.no_grad():
        upgraded.interpolation_gate.fill_(1.0)
    changed = upgraded(x, t, keyed) - plain(x, t, keyed)
    baseline, covered = interpolate_keys(keyed.keyframes, keyed.keyframe_mask)
    torch.testing.assert_close(changed, baseline, atol=1e-5, rtol=0)
    assert covered[:, :, :67].all() and not covered[:, :, 67:].any()
    with pytest.raises(InputError, match="local guidance"):
        ModelConfig(**SMALL, interpolation=True, local_guidance=False)


@pytest.mark.parametrize("cond_dim", [384, 64])  # 64: key and value sizes equal the query's (one packed weight)
@pytest.mark.parametrize("batch,tokens", [(1, 1), (2, 7), (5, 33)])
def test_cross_attention_matches_torch_multihead_attention(batch, tokens, cond_dim):
    from torch import nn

    from keytween.model import attend

    torch.manual_seed(batch * tokens)
    attention = nn.MultiheadAttention(64, 4, kdim=cond_dim, vdim=cond_dim, batch_first=True)
    query = torch.randn(batch, 48, 64, requires_grad=True)
    cond = torch.randn(batch, tokens, cond_dim)
    padding = torch.rand(batch, tokens) < 0.4
    padding[:, 0] = False  # every row sees at least one token
    for precision in (torch.float32, torch.bfloat16):
        with torch.autocast("cpu", dtype=precision, enabled=precision == torch.bfloat16):
            expected = attention(query, cond, cond, key_padding_mask=padding, need_weights=False)[0]
            ours = attend(attention, query, cond, padding)
        assert torch.equal(ours, expected)
    expected = attention(query, cond, cond, key_padding_mask=padding, need_weights=False)[0]
    (expected_grad,) = torch.autograd.grad(expected.square().sum(), query)
    (our_grad,) = torch.autograd.grad(attend(attention, query, cond, padding).square().sum(), query)
    attention.eval()
    assert torch.equal(our_grad, expected_grad)
    with torch.inference_mode():
        expected = attention(query, cond, cond, key_padding_mask=padding, need_weights=False)[0]
        assert torch.equal(attend(attention, query, cond, padding), expected)
