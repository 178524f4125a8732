"""The blind student (Lee et al. 2020): a history encoder (a causal TCN over the last W proprioceptive frames,
or an MLP over a short flattened window) gives a latent l_t, and the teacher's MLP head maps [o_t, l_t] to the
action. Trained by `learning/distillation.py` to match the teacher's action and its privileged latent l̄_t.

Three ways to run it, equal to each other (tests/test_student.py):
- streaming (`forward`, rsl_rl's interface): one frame per call, the encoder's per-layer caches carry the
  history; rows marked by `reset(dones)` are re-padded with their next frame (the padding rule of
  `mdp/history.py`); `prime(past)` rebuilds the caches from given frames (after a weight update);
- a window (`act_window`, the ONNX export and the deploy runner): (B, W, D) frames → action, latent;
- a sequence (`act_sequence`, training): one encoder pass over [context + rollout] with episode starts.
Inputs are normalized with the teacher's o_t statistics (frozen), so the head sees what the teacher's saw.

As an RL actor (`distribution_cfg`, e.g. rsl_rl's GaussianDistribution with a learned log-std): the mean is the
deterministic output above, so a DAgger checkpoint starts it unchanged; log-probs, entropy and KL follow rsl_rl's
model interface (`update_distribution` after `act_sequence`). A checkpoint without the std loads with the default
std; a deterministic model (evaluation, export) loading an RL checkpoint drops the std and acts with the mean.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.modules import MLP, EmpiricalNormalization, HiddenState
from rsl_rl.utils import resolve_class

from legged_lbc.learning.models.history_encoders import forward_sequence_episodes, make_history_encoder


class StudentModel(nn.Module):
    """[o_t, encoder(o_{t-H..t})] → MLP head → action; rsl_rl's model interface (resolved by `class_name`)."""

    is_recurrent: bool = False

    def __init__(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int,
                 history: int = 100, encoder: str = "tcn", latent_dim: int = 64,
                 hidden_dims: tuple[int, ...] | list[int] = (256, 128, 64), activation: str = "elu",
                 encoder_cfg: dict | None = None, train_head: bool = True, distribution_cfg: dict | None = None,
                 **kwargs) -> None:
        super().__init__()
        self.obs_groups = obs_groups[obs_set]
        self.input_dim = int(sum(obs[g].shape[-1] for g in self.obs_groups))
        self.output_dim, self.history, self.latent_dim = output_dim, history, latent_dim
        self.obs_normalizer = EmpiricalNormalization(self.input_dim)
        self.encoder = make_history_encoder(encoder, self.input_dim, history, latent_dim=latent_dim,
                                            **(encoder_cfg or {}))
        self.mlp = MLP(self.input_dim + latent_dim, output_dim, list(hidden_dims), activation)
        self.mlp.requires_grad_(train_head)
        self._state = None
        self._pending: torch.Tensor | None = None   # rows to re-pad at the next forward (episode restarted)
        self.distribution = None
        if distribution_cfg is not None:
            dist_class, dist_cfg = resolve_class(dict(distribution_cfg))
            self.distribution = dist_class(output_dim, **dist_cfg)
            if self.distribution.input_dim != output_dim:
                raise ValueError("the student's distribution must take the head's mean only (state-independent std)")
        self.register_load_state_dict_pre_hook(_distribution_keys_hook)

    # ------------------------------------------------------------------ the three ways to run it
    def frame(self, obs: TensorDict) -> torch.Tensor:
        """The normalized o_t (B, D) of an observation TensorDict."""
        return self.obs_normalizer(torch.cat([obs[g] for g in self.obs_groups], dim=-1))

    def forward(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None,
                stochastic_output: bool = False) -> torch.Tensor:
        """Streaming: consume this step's frame, return the action: the mean, or with `stochastic_output` (an RL
        actor only) a sample of the distribution around it."""
        x = self.frame(obs)
        if self._state is None or self._state.buffers and self._state.buffers[0].shape[0] != x.shape[0]:
            self._state = self.encoder.init_state(x)
        elif self._pending is not None and self._pending.any():
            self.encoder.reset_state(self._state, self._pending, x)
        self._pending = None
        latent, self._state = self.encoder.step(self._state, x)
        mean = self.mlp(torch.cat([x, latent], dim=-1))
        if stochastic_output and self.distribution is not None:
            self.distribution.update(mean)
            return self.distribution.sample()
        return mean

    def act_window(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, W, D) raw frames, oldest first → (action (B, A), latent (B, L))."""
        x = self.obs_normalizer(window)
        latent = self.encoder(x)
        return self.mlp(torch.cat([x[:, -1], latent], dim=-1)), latent

    def act_sequence(self, frames: torch.Tensor, episode_start: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, L, D) raw frames with (B, L) episode starts → actions (B, L - history, A) and latents for every
        frame that has `history` frames before it in the sequence (windows padded at episode starts)."""
        x = self.obs_normalizer(frames)
        latent = forward_sequence_episodes(self.encoder, x, episode_start)
        return self.mlp(torch.cat([x[:, self.history:], latent], dim=-1)), latent

    @torch.no_grad()
    def prime(self, past: torch.Tensor) -> None:
        """Rebuild the streaming caches from (B, history, D) raw past frames (already padded), e.g. after the
        weights changed; the next `forward` consumes the current frame."""
        if self.history == 0:
            self._state = None      # nothing to remember: the next forward starts from its frame
        else:
            self._state = self.encoder.init_state_from_history(self.obs_normalizer(past))
        self._pending = None

    # ------------------------------------------------------------------ rsl_rl's model interface
    def reset(self, dones: torch.Tensor | None = None, hidden_state: HiddenState = None) -> None:
        """Mark envs whose episode ended: their window restarts from the next frame (None: all envs)."""
        if dones is None:
            self._state = None
            return
        d = dones.to(torch.bool).view(-1)
        self._pending = d if self._pending is None else self._pending | d

    def get_hidden_state(self) -> HiddenState:
        return None

    def detach_hidden_state(self, dones: torch.Tensor | None = None) -> None:
        pass

    def update_normalization(self, obs: TensorDict) -> None:
        """The normalizer holds the teacher's o_t statistics and stays frozen."""

    @property
    def output_std(self) -> torch.Tensor:
        """The action std (rsl_rl's logger reads this); zero for a deterministic student."""
        if self.distribution is None:
            return torch.zeros(self.output_dim)
        d = self.distribution
        if getattr(d, "std_type", "scalar") == "log":
            return d.log_std_param.detach().clamp(*d.log_std_range).exp()
        return d.std_param.detach().clamp(*d.std_range)

    # ------------------------------------------------------------------ the RL actor (rsl_rl's MLPModel interface)
    def update_distribution(self, mean: torch.Tensor) -> None:
        """Set the action distribution around `mean` (e.g. `act_sequence`'s actions) for the accessors below."""
        self._require_distribution().update(mean)

    @property
    def output_mean(self) -> torch.Tensor:
        return self._require_distribution().mean

    @property
    def output_entropy(self) -> torch.Tensor:
        return self._require_distribution().entropy

    @property
    def output_distribution_params(self) -> tuple[torch.Tensor, ...]:
        return self._require_distribution().params

    def get_output_log_prob(self, outputs: torch.Tensor) -> torch.Tensor:
        return self._require_distribution().log_prob(outputs)

    def get_kl_divergence(self, old_params: tuple[torch.Tensor, ...],
                          new_params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return self._require_distribution().kl_divergence(old_params, new_params)

    def _require_distribution(self):
        if self.distribution is None:
            raise RuntimeError("this student is deterministic: build it with distribution_cfg to use it as an RL actor")
        return self.distribution

    @torch.no_grad()
    def init_from_teacher(self, teacher: nn.Module) -> None:
        """Copy the teacher's o_t normalization and its MLP head (Lee et al. 2020: the head starts as the
        teacher's). The teacher's first input group must be the same o_t as the student's."""
        d = self.input_dim
        tn = teacher.obs_normalizer
        if isinstance(tn, EmpiricalNormalization):
            for name in ("_mean", "_var", "_std"):
                getattr(self.obs_normalizer, name).copy_(getattr(tn, name)[:, :d])
            self.obs_normalizer.count.copy_(tn.count)
        if teacher.proprio_dim != d or teacher.latent_dim != self.latent_dim:
            raise ValueError(f"teacher o_t / latent sizes {teacher.proprio_dim} / {teacher.latent_dim} differ from the "
                             f"student's {d} / {self.latent_dim}")
        self.mlp.load_state_dict(teacher.mlp.state_dict())


def _distribution_keys_hook(module: StudentModel, state_dict: dict, prefix: str, *args) -> None:
    """Load-time compatibility of the action distribution's parameters: a deterministic student ignores them (it
    acts with the mean, which is all of an RL checkpoint that evaluation and export use); an RL actor loading a
    checkpoint without them (DAgger) keeps its default std."""
    key = prefix + "distribution."
    if module.distribution is None:
        for k in [k for k in state_dict if k.startswith(key)]:
            del state_dict[k]
        return
    for name, value in module.distribution.state_dict().items():
        state_dict.setdefault(key + name, value.clone())
