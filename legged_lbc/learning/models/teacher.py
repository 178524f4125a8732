"""The privileged teacher (Lee et al. 2020): privileged x_t → encoder → latent l̄, concatenated with the
measurable o_t, MLP head → actions. An rsl_rl `MLPModel`, so its PPO and runners train it unchanged;
`as_onnx` gives the deterministic actor with its encoder for ONNX export (legged_lbc/deploy/export.py)."""

from __future__ import annotations

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP, HiddenState


class TeacherModel(MLPModel):
    """MLPModel whose input is [o_t, encoder(x_t)] instead of [o_t, x_t].

    The first group of the observation set is o_t (`policy`), the others (`privileged`) form x_t.
    Normalization (if enabled) is applied to the concatenated raw groups before the split.
    """

    def __init__(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int,
                 latent_dim: int = 64, encoder_hidden_dims: tuple[int, ...] | list[int] = (),
                 **kwargs) -> None:
        groups = obs_groups[obs_set]
        self.proprio_dim = int(obs[groups[0]].shape[-1])
        self.privileged_dim = int(sum(obs[g].shape[-1] for g in groups[1:]))
        self.latent_dim = latent_dim
        super().__init__(obs, obs_groups, obs_set, output_dim, **kwargs)
        if encoder_hidden_dims:
            self.encoder = MLP(self.privileged_dim, latent_dim, list(encoder_hidden_dims), "elu")
        else:
            self.encoder = nn.Linear(self.privileged_dim, latent_dim)  # their release: one linear layer

    def _get_latent_dim(self) -> int:
        return self.proprio_dim + self.latent_dim

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None,
                   hidden_state: HiddenState = None) -> torch.Tensor:
        x = torch.cat([obs[g] for g in self.obs_groups], dim=-1)
        x = self.obs_normalizer(x)
        proprio, privileged = x[..., : self.proprio_dim], x[..., self.proprio_dim:]
        return torch.cat([proprio, self.encoder(privileged)], dim=-1)

    def privileged_latent(self, obs: TensorDict) -> torch.Tensor:
        """The teacher's latent l̄ (the student's latent-loss target)."""
        return self.get_latent(obs)[..., self.proprio_dim:]

    def act_from_latent(self, proprio_normalized: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """Deterministic action from normalized o_t and a latent (the student reuses this head)."""
        out = self.mlp(torch.cat([proprio_normalized, latent], dim=-1))
        return self.distribution.deterministic_output(out) if self.distribution is not None else out

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        """The deterministic actor for ONNX export: raw (policy, privileged) → (actions, latent), normalization
        inside. rsl_rl's `MLPModel.as_onnx` would feed the raw concatenation to the head and drop the encoder."""
        return _OnnxTeacher(self)


class _OnnxTeacher(nn.Module):
    """Export wrapper of a TeacherModel: the same normalizer, encoder and head (`act_from_latent`)."""

    is_recurrent: bool = False
    input_names = ["policy", "privileged"]
    output_names = ["actions", "latent"]

    def __init__(self, model: TeacherModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, policy: torch.Tensor, privileged: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.model
        x = m.obs_normalizer(torch.cat([policy, privileged], dim=-1))
        proprio, latent = x[..., : m.proprio_dim], m.encoder(x[..., m.proprio_dim:])
        return m.act_from_latent(proprio, latent), latent

    def get_dummy_inputs(self) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(1, self.model.proprio_dim), torch.zeros(1, self.model.privileged_dim)
