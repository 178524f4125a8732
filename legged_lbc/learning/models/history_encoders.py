"""Temporal encoders for the student (Lee et al. 2020 TCN student, made cheap for CPU).

Contract shared by every encoder here:

* A *window* is ``W = history + 1`` consecutive frames ``(B, W, D)``, oldest first; the last one is o_t.
* At episode start the window is left-padded by repeating the episode's first frame.
* ``forward(window) -> (B, latent_dim)`` depends only on the W frames (``receptive_field == W``).
* ``forward_sequence(frames (B, L, D)) -> (B, L - history, latent_dim)``: output j == forward(frames[:, j:j+W]),
  computed in one pass over the whole sequence (it knows nothing of episodes; see forward_sequence_episodes).
* Streaming: ``state = init_state(f0)`` fills the history with ``history`` copies of f0 (it consumes no frame);
  every ``step(state, frame)`` consumes one frame, so the episode's first call is ``step(state, f0)`` and returns
  forward of W copies of f0. ``reset_state(state, mask, first_frames)`` re-pads the masked rows the same way;
  ``init_state_from_history(past (B, history, D))`` primes the caches from given (already padded) past frames.
  Streaming is meant for rollouts under ``torch.no_grad()``/``inference_mode``; caches hold detached values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["EncoderState", "TemporalConvEncoder", "MLPHistoryEncoder", "forward_sequence_episodes",
           "make_history_encoder", "tcn_dilations"]


@dataclass
class EncoderState:
    """Streaming state: per-layer ring buffers ``(B, M, C)`` and the number of frames consumed ``t``.

    All rows share ``t``; a reset fills a row's whole buffer with one constant, so the ring position is irrelevant.
    """

    buffers: list[torch.Tensor] = field(default_factory=list)
    t: int = 0


def _latent_act(name: str) -> nn.Module:
    if name == "tanh":
        return nn.Tanh()
    if name == "none":
        return nn.Identity()
    raise ValueError(f"latent_activation must be 'tanh' or 'none'; got {name!r}")


def tcn_dilations(history: int, kernel_size: int) -> tuple[int, ...]:
    """Dilations 1, 2, 4, ... (while their sum ≤ history/(k-1)) plus the remainder: 1 + (k-1)·Σd == history + 1."""
    if kernel_size < 2:
        raise ValueError(f"kernel_size must be >= 2; got {kernel_size}")
    if history < 0:
        raise ValueError(f"history must be >= 0; got {history}")
    k1 = kernel_size - 1
    if history % k1:
        lo, hi = history - history % k1, history - history % k1 + k1
        raise ValueError(f"history must be a multiple of kernel_size - 1 = {k1}; got {history}, use {lo} or {hi}")
    budget, dils, d = history // k1, [], 1
    while sum(dils) + d <= budget:
        dils.append(d)
        d *= 2
    if budget - sum(dils) > 0:
        dils.append(budget - sum(dils))
    return tuple(dils)


def _ring_table(size: int, taps: list[int]) -> torch.Tensor:
    """(size, len(taps)) slots: row r (= t mod size) gives the slots of times t - lag for each lag in taps."""
    r = torch.arange(size).unsqueeze(1)
    return (r - torch.tensor(taps).unsqueeze(0)) % size


def _mask_rows(mask: torch.Tensor, buf: torch.Tensor) -> torch.Tensor:
    """Row indices of a (B,) env mask (bool or 0/1), on buf's device (a host sync on GPU)."""
    mask = mask.reshape(-1).to(device=buf.device, dtype=torch.bool)
    if mask.numel() != buf.shape[0]:
        raise ValueError(f"env_mask has {mask.numel()} entries for a state of {buf.shape[0]} rows")
    return mask.nonzero().squeeze(1)


class TemporalConvEncoder(nn.Module):
    """Per-frame Linear → residual valid causal dilated convs (ReLU) → multi-scale readout of the last position.

    Block l: ``h_l = h_{l-1}[..., (k-1)·d_l:] + relu(conv_{d_l}(h_{l-1}))``; the latent is
    ``act(Linear(cat(h_0[-1], ..., h_L[-1])))``. History 0 gives no conv blocks ("TCN-1").
    """

    def __init__(self, input_dim: int, history: int, channels: int = 34, kernel_size: int = 5,
                 latent_dim: int = 64, latent_activation: str = "tanh") -> None:
        super().__init__()
        self.input_dim, self.history, self.channels = input_dim, history, channels
        self.kernel_size, self.latent_dim = kernel_size, latent_dim
        self.dilations: tuple[int, ...] = tcn_dilations(history, kernel_size)
        self.receptive_field: int = 1 + (kernel_size - 1) * sum(self.dilations)
        assert self.receptive_field == history + 1
        self.input_proj = nn.Linear(input_dim, channels)
        self.convs = nn.ModuleList(nn.Conv1d(channels, channels, kernel_size, dilation=d) for d in self.dilations)
        self.readout = nn.Linear(channels * (len(self.dilations) + 1), latent_dim)
        self.latent_act = _latent_act(latent_activation)
        # Streaming: layer l caches its input at the last (k-1)·d_l + 1 times; row r of the table holds the
        # ring slots of the k taps (oldest first) when the newest time t has t mod size == r.
        self._ring_sizes = [(kernel_size - 1) * d + 1 for d in self.dilations]
        for i, (d, m) in enumerate(zip(self.dilations, self._ring_sizes)):
            lags = [(kernel_size - 1 - j) * d for j in range(kernel_size)]
            self.register_buffer(f"_taps{i}", _ring_table(m, lags), persistent=False)

    # ---------------------------------------------------------------- batch (training / export)
    def _features(self, frames: torch.Tensor, n_out: int) -> torch.Tensor:
        """(B, L, D) → (B, n_out, (n_blocks+1)·C): every layer's activations at the last n_out positions."""
        proj = self.input_proj  # as W @ x^T: (B, C, L) comes out contiguous for the convs
        h = torch.matmul(proj.weight, frames.transpose(1, 2)) + proj.bias.unsqueeze(1)
        outs = [h[:, :, h.shape[2] - n_out:]]
        for conv, d in zip(self.convs, self.dilations):
            h = h[:, :, (self.kernel_size - 1) * d:] + F.relu(conv(h))
            outs.append(h[:, :, h.shape[2] - n_out:])
        return torch.cat(outs, dim=1).transpose(1, 2)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        """(B, W, D) window (oldest first) → (B, latent_dim)."""
        if not torch.jit.is_tracing() and (window.dim() != 3 or window.shape[1] != self.receptive_field):
            raise ValueError(f"expected a window (B, {self.receptive_field}, {self.input_dim}); "
                             f"got {tuple(window.shape)}")
        return self.latent_act(self.readout(self._features(window, 1)[:, 0]))

    def forward_sequence(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, L, D) → (B, L - history, latent_dim); output j == forward(frames[:, j:j+W]). One conv pass."""
        if frames.dim() != 3 or frames.shape[1] < self.receptive_field:
            raise ValueError(f"expected frames (B, L >= {self.receptive_field}, {self.input_dim}); "
                             f"got {tuple(frames.shape)}")
        n_out = frames.shape[1] - self.history
        return self.latent_act(self.readout(self._features(frames, n_out)))

    # ---------------------------------------------------------------- streaming (rollouts)
    def _const_inputs(self, first_frame: torch.Tensor) -> list[torch.Tensor]:
        """Per-layer inputs (B, C) when every frame equals first_frame (constant in time at every layer)."""
        h = self.input_proj(first_frame)
        ins = []
        for conv in self.convs:
            ins.append(h)
            h = h + F.relu(F.linear(h, conv.weight.sum(dim=2), conv.bias))
        return ins

    @torch.no_grad()
    def init_state(self, first_frame: torch.Tensor) -> EncoderState:
        """Caches for `history` copies of first_frame (B, D); the next step(state, f) consumes the current frame."""
        ins = self._const_inputs(first_frame)
        bufs = [x.unsqueeze(1).expand(-1, m, -1).contiguous() for x, m in zip(ins, self._ring_sizes)]
        return EncoderState(bufs, 0)

    @torch.no_grad()
    def init_state_from_history(self, past: torch.Tensor) -> EncoderState:
        """Caches for `history` given (already padded) past frames (B, H, D), oldest first, so that the next
        step(state, f) == forward(cat(past, f)). Use it to re-prime caches after the weights changed."""
        if past.dim() != 3 or past.shape[1] != self.history:
            raise ValueError(f"expected past frames (B, {self.history}, {self.input_dim}); got {tuple(past.shape)}")
        h = torch.matmul(self.input_proj.weight, past.transpose(1, 2)) + self.input_proj.bias.unsqueeze(1)
        bufs = []
        for conv, d, m in zip(self.convs, self.dilations, self._ring_sizes):  # times -m+1..-1 → slots 1..m-1
            bufs.append(torch.cat([h.new_zeros(h.shape[0], 1, h.shape[1]), h[:, :, h.shape[2] - m + 1:].mT], 1))
            if len(bufs) < len(self.convs):  # the last block's output spans no past frame
                h = h[:, :, (self.kernel_size - 1) * d:] + F.relu(conv(h))
        return EncoderState(bufs, 0)

    @torch.no_grad()
    def reset_state(self, state: EncoderState, env_mask: torch.Tensor, first_frame: torch.Tensor) -> EncoderState:
        """In place: rows where env_mask is set are re-padded with their first_frame (B, D) rows. Returns state."""
        if not state.buffers:
            return state
        idx = _mask_rows(env_mask, state.buffers[0])
        if idx.numel():
            for buf, x in zip(state.buffers, self._const_inputs(first_frame.index_select(0, idx))):
                buf.index_copy_(0, idx, x.unsqueeze(1).expand(-1, buf.shape[1], -1))
        return state

    def step(self, state: EncoderState, frame: torch.Tensor) -> tuple[torch.Tensor, EncoderState]:
        """Consume one frame (B, D) → (latent (B, latent_dim), state); state is updated in place."""
        h = self.input_proj(frame)
        outs = [h]
        bsz, k = h.shape[0], self.kernel_size
        for i, conv in enumerate(self.convs):
            buf = state.buffers[i]
            buf[:, state.t % buf.shape[1]].copy_(h.detach())
            taps = buf.index_select(1, getattr(self, f"_taps{i}")[state.t % buf.shape[1]])  # (B, k, C)
            w = conv.weight.permute(0, 2, 1).reshape(self.channels, k * self.channels)
            h = h + F.relu(torch.addmm(conv.bias, taps.view(bsz, k * self.channels), w.t()))
            outs.append(h)
        state.t += 1
        return self.latent_act(self.readout(torch.cat(outs, dim=1))), state


class MLPHistoryEncoder(nn.Module):
    """Baseline: MLP (ELU hidden layers) over the flattened window (B, W·D) → latent."""

    def __init__(self, input_dim: int, history: int, hidden_dims: tuple[int, ...] | list[int] = (256, 128),
                 latent_dim: int = 64, latent_activation: str = "tanh") -> None:
        super().__init__()
        if history < 0:
            raise ValueError(f"history must be >= 0; got {history}")
        self.input_dim, self.history, self.latent_dim = input_dim, history, latent_dim
        self.receptive_field: int = history + 1
        layers: list[nn.Module] = []
        dim = input_dim * self.receptive_field
        for hd in hidden_dims:
            layers += [nn.Linear(dim, hd), nn.ELU()]
            dim = hd
        layers += [nn.Linear(dim, latent_dim), _latent_act(latent_activation)]
        self.mlp = nn.Sequential(*layers)
        w = self.receptive_field  # ring of the last W frames; row r (newest slot) → slots oldest first
        self.register_buffer("_order", _ring_table(w, list(range(w - 1, -1, -1))), persistent=False)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        """(B, W, D) window (oldest first) → (B, latent_dim)."""
        if not torch.jit.is_tracing() and (window.dim() != 3 or window.shape[1] != self.receptive_field):
            raise ValueError(f"expected a window (B, {self.receptive_field}, {self.input_dim}); "
                             f"got {tuple(window.shape)}")
        return self.mlp(window.reshape(window.shape[0], -1))

    def forward_sequence(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, L, D) → (B, L - history, latent_dim); output j == forward(frames[:, j:j+W])."""
        if frames.dim() != 3 or frames.shape[1] < self.receptive_field:
            raise ValueError(f"expected frames (B, L >= {self.receptive_field}, {self.input_dim}); "
                             f"got {tuple(frames.shape)}")
        win = frames.unfold(1, self.receptive_field, 1).transpose(2, 3)  # (B, L-H, W, D)
        return self.mlp(win.reshape(frames.shape[0], win.shape[1], -1))

    @torch.no_grad()
    def init_state(self, first_frame: torch.Tensor) -> EncoderState:
        """Ring of W copies of first_frame (B, D); the next step(state, f) consumes the current frame."""
        buf = first_frame.unsqueeze(1).expand(-1, self.receptive_field, -1).contiguous()
        return EncoderState([buf], 0)

    @torch.no_grad()
    def init_state_from_history(self, past: torch.Tensor) -> EncoderState:
        """Ring holding (already padded) past frames (B, H, D); the next step(state, f) == forward(cat(past, f))."""
        if past.dim() != 3 or past.shape[1] != self.history:
            raise ValueError(f"expected past frames (B, {self.history}, {self.input_dim}); got {tuple(past.shape)}")
        return EncoderState([torch.cat([past.new_zeros(past.shape[0], 1, past.shape[2]), past], dim=1)], 0)

    @torch.no_grad()
    def reset_state(self, state: EncoderState, env_mask: torch.Tensor, first_frame: torch.Tensor) -> EncoderState:
        """In place: rows where env_mask is set are re-padded with their first_frame (B, D) rows. Returns state."""
        buf = state.buffers[0]
        idx = _mask_rows(env_mask, buf)
        if idx.numel():
            buf.index_copy_(0, idx, first_frame.index_select(0, idx).unsqueeze(1).expand(-1, buf.shape[1], -1))
        return state

    def step(self, state: EncoderState, frame: torch.Tensor) -> tuple[torch.Tensor, EncoderState]:
        """Consume one frame (B, D) → (latent (B, latent_dim), state); state is updated in place."""
        buf = state.buffers[0]
        r = state.t % buf.shape[1]
        buf[:, r].copy_(frame.detach())
        window = buf.index_select(1, self._order[r])
        state.t += 1
        return self.mlp(window.view(buf.shape[0], -1)), state


def forward_sequence_episodes(encoder: nn.Module, frames: torch.Tensor, episode_start: torch.Tensor) -> torch.Tensor:
    """Episode-aware forward_sequence: (B, L, D), episode_start (B, L) bool (True at each episode's first frame)
    → (B, L - history, latent_dim); output j is forward of the window ending at frame j + history, left-padded
    with its episode's first frame. One conv pass, then only the windows that cross an episode start are
    recomputed from gathered padded windows. Frames before a row's first marked start count as one episode.
    """
    out, hist = encoder.forward_sequence(frames), encoder.history
    if hist == 0:
        return out
    t = torch.arange(frames.shape[1], device=frames.device)
    start = torch.where(episode_start.to(torch.bool), t, 0).cummax(dim=1).values[:, hist:]  # (B, L-H)
    b, j = (start > t[: start.shape[1]]).nonzero(as_tuple=True)
    if b.numel() == 0:
        return out
    idx = torch.maximum(j.unsqueeze(1) + t[: hist + 1], start[b, j].unsqueeze(1))  # (N, W) padded frame indices
    return out.index_put((b, j), encoder(frames[b.unsqueeze(1), idx]))


_KINDS = {"tcn": TemporalConvEncoder, "mlp": MLPHistoryEncoder}


def make_history_encoder(kind: str, input_dim: int, history: int, **kwargs) -> nn.Module:
    """Build an encoder by kind ("tcn" or "mlp"); kwargs go to its constructor."""
    if kind not in _KINDS:
        raise ValueError(f"unknown history encoder kind {kind!r}; valid kinds: {sorted(_KINDS)}")
    return _KINDS[kind](input_dim, history, **kwargs)
