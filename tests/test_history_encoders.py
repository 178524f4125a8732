"""Student history encoders: receptive field, sequence/window/streaming equivalence, ONNX export."""

from __future__ import annotations

import pytest
import torch

from legged_lbc.learning.models.history_encoders import (MLPHistoryEncoder, TemporalConvEncoder,
                                                         forward_sequence_episodes, make_history_encoder,
                                                         tcn_dilations)

D = 10  # small frames keep the tests fast


def _make(kind: str, history: int, **kw) -> torch.nn.Module:
    torch.manual_seed(0)
    kw = {"channels": 16, **kw} if kind == "tcn" else {"hidden_dims": (32, 16), **kw}
    return make_history_encoder(kind, D, history, latent_dim=8, **kw).eval()


@pytest.mark.parametrize("history,kernel,expected", [
    (100, 5, (1, 2, 4, 8, 10)), (20, 5, (1, 2, 2)), (0, 5, ()), (4, 5, (1,)), (8, 5, (1, 1)),
    (96, 5, (1, 2, 4, 8, 9)), (12, 3, (1, 2, 3)),
])
def test_dilations_and_receptive_field(history, kernel, expected):
    assert tcn_dilations(history, kernel) == expected
    enc = TemporalConvEncoder(D, history, kernel_size=kernel)
    assert enc.dilations == expected
    assert enc.receptive_field == history + 1 == 1 + (kernel - 1) * sum(expected)


def test_bad_history_raises():
    with pytest.raises(ValueError, match=r"multiple of kernel_size - 1 = 4; got 98, use 96 or 100"):
        TemporalConvEncoder(D, 98)
    with pytest.raises(ValueError, match="latent_activation"):
        TemporalConvEncoder(D, 4, latent_activation="relu")
    with pytest.raises(ValueError, match=r"valid kinds: \['mlp', 'tcn'\]"):
        make_history_encoder("lstm", D, 4)


def test_default_tcn_size():
    """Default TCN(124-d, history 100): dilations (1, 2, 4, 8, 10), 46,440 parameters."""
    enc = TemporalConvEncoder(124, 100)
    assert enc.dilations == (1, 2, 4, 8, 10)
    assert sum(p.numel() for p in enc.parameters()) == 46_440
    assert enc(torch.zeros(2, 101, 124)).shape == (2, 64)


@pytest.mark.parametrize("kind", ["tcn", "mlp"])
def test_wrong_window_length_raises(kind):
    enc = _make(kind, 8)
    with pytest.raises(ValueError, match="window"):
        enc(torch.zeros(2, 8, D))
    with pytest.raises(ValueError, match="frames"):
        enc.forward_sequence(torch.zeros(2, 8, D))


@pytest.mark.parametrize("kind,history", [("tcn", 0), ("tcn", 20), ("tcn", 100), ("mlp", 0), ("mlp", 20)])
def test_causal_receptive_field(kind, history):
    """Perturbing frame p changes exactly the outputs whose window [j, j+history] contains p."""
    enc, w = _make(kind, history), history + 1
    assert enc.receptive_field == w
    frames = torch.randn(2, w + 15, D)
    with torch.no_grad():
        base = enc.forward_sequence(frames)
        for p in (0, 7, w - 1, w + 4, w + 14):
            pert = frames.clone()
            pert[:, p] += 3.0
            changed = (enc.forward_sequence(pert) - base).abs().amax(dim=(0, 2)) > 1e-6
            expected = torch.tensor([j <= p <= j + history for j in range(base.shape[1])])
            assert torch.equal(changed, expected), (p, changed, expected)


@pytest.mark.parametrize("kind,history", [("tcn", 0), ("tcn", 8), ("tcn", 20), ("tcn", 100), ("mlp", 0),
                                          ("mlp", 12)])
def test_forward_sequence_matches_windows(kind, history):
    enc, w = _make(kind, history), history + 1
    frames = torch.randn(3, w + 9, D)
    with torch.no_grad():
        seq = enc.forward_sequence(frames)
        assert seq.shape == (3, 10, 8)
        for j in range(seq.shape[1]):
            torch.testing.assert_close(seq[:, j], enc(frames[:, j:j + w]), atol=1e-5, rtol=0)


def _padded_window(episode: list[torch.Tensor], w: int) -> torch.Tensor:
    """The contract's window at the newest frame of an episode: left-padded with the episode's first frame."""
    frames = episode[-w:]
    return torch.stack([episode[0]] * (w - len(frames)) + frames)


@pytest.mark.parametrize("kind,history", [("tcn", 0), ("tcn", 8), ("tcn", 20), ("tcn", 100), ("mlp", 12)])
def test_streaming_matches_padded_windows(kind, history):
    """30 steps with resets of some envs at steps 11 and 19; each step == forward(padded window)."""
    enc, w, n_env = _make(kind, history), history + 1, 5
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(n_env, D, generator=gen)
    episodes = [[obs[i]] for i in range(n_env)]
    resets = {11: torch.tensor([True, False, True, False, False]), 19: torch.tensor([False, True, True, False, True])}
    with torch.no_grad():
        state = enc.init_state(obs)
        for t in range(30):
            latent, state = enc.step(state, obs)
            ref = enc(torch.stack([_padded_window(ep, w) for ep in episodes]))
            torch.testing.assert_close(latent, ref, atol=1e-5, rtol=0)
            obs = torch.randn(n_env, D, generator=gen)  # env.step: done envs already return their first frame
            mask = resets.get(t, torch.zeros(n_env, dtype=torch.bool))
            enc.reset_state(state, mask, obs)
            for i in range(n_env):
                episodes[i] = [obs[i]] if mask[i] else episodes[i] + [obs[i]]


@pytest.mark.parametrize("kind,history", [("tcn", 0), ("tcn", 8), ("tcn", 20), ("mlp", 8)])
def test_forward_sequence_episodes_pads_at_starts(kind, history):
    """Sequence training with resets inside [context + rollout] equals forward of the padded windows."""
    enc, w, n_out = _make(kind, history), history + 1, 12
    frames = torch.randn(4, history + n_out, D, requires_grad=True)
    starts = torch.zeros(4, history + n_out, dtype=torch.bool)
    starts[0, history + 3] = starts[1, 2] = starts[1, history + 5] = starts[2, history] = True  # row 3: none
    out = forward_sequence_episodes(enc, frames, starts)
    out.sum().backward()  # differentiable through the recomputed windows
    assert frames.grad is not None
    with torch.no_grad():
        for b in range(4):
            episodes: list[list[torch.Tensor]] = [[]]
            for t in range(frames.shape[1]):
                if starts[b, t] and episodes[-1]:
                    episodes.append([])
                episodes[-1].append(frames[b, t])
                if t >= history:
                    ref = enc(_padded_window(episodes[-1], w).unsqueeze(0))[0]
                    torch.testing.assert_close(out[b, t - history], ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("kind", ["tcn", "mlp"])
def test_first_step_is_constant_window(kind):
    """init_state(f0) pads the history; step(state, f0) consumes f0 and equals forward of W copies of f0."""
    enc = _make(kind, 20)
    f0 = torch.randn(4, D)
    with torch.no_grad():
        latent, _ = enc.step(enc.init_state(f0), f0)
        torch.testing.assert_close(latent, enc(f0.unsqueeze(1).expand(-1, 21, -1)), atol=1e-5, rtol=0)


@pytest.mark.parametrize("kind,history", [("tcn", 0), ("tcn", 20), ("tcn", 100), ("mlp", 0), ("mlp", 12)])
def test_state_from_history(kind, history):
    """init_state_from_history(past) then steps == forward of the sliding windows over [past, new frames]."""
    enc = _make(kind, history)
    frames = torch.randn(3, history + 25, D)
    with torch.no_grad():
        state = enc.init_state_from_history(frames[:, :history])
        for t in range(history, frames.shape[1]):
            latent, state = enc.step(state, frames[:, t])
            torch.testing.assert_close(latent, enc(frames[:, t - history:t + 1]), atol=1e-5, rtol=0)
        with pytest.raises(ValueError, match="past frames"):
            enc.init_state_from_history(frames[:, :history + 1])


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("kind,history", [("tcn", 100), ("mlp", 8)])
def test_onnx_roundtrip(kind, history, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    enc, w = _make(kind, history), history + 1
    path = tmp_path / "enc.onnx"
    torch.onnx.export(enc, (torch.randn(2, w, D),), str(path), dynamo=False, opset_version=18,
                      input_names=["window"], output_names=["latent"],
                      dynamic_axes={"window": {0: "batch"}, "latent": {0: "batch"}})
    assert [p.name for p in tmp_path.iterdir()] == ["enc.onnx"]  # one file, no external data
    window = torch.randn(5, w, D)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (out,) = sess.run(None, {"window": window.numpy()})
    with torch.no_grad():
        torch.testing.assert_close(torch.from_numpy(out), enc(window), atol=1e-5, rtol=0)


def test_mlp_class_via_factory():
    assert isinstance(make_history_encoder("mlp", D, 4), MLPHistoryEncoder)
    assert isinstance(make_history_encoder("tcn", D, 4, channels=8), TemporalConvEncoder)
