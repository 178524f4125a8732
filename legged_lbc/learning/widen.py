"""A trained teacher checkpoint given privileged observation terms it was not trained with (appended to x_t, e.g.
`env.privileged_body`; docs/design.md §7): the new inputs enter the actor's encoder and the critic's first layer
with zero weights, so the widened teacher acts and values exactly as before, and PPO learns their weights from
there. Their normalizer statistics are set from samples of the new terms (the normalizer's count is the old
run's, so it would move them only slowly), and the optimizer's moments for the new weights start at zero, so a
resumed run continues its Adam state."""

from __future__ import annotations

import torch

from legged_lbc.learning.checkpoint import CheckpointError

NORMALIZER_STATS = ("obs_normalizer._mean", "obs_normalizer._var", "obs_normalizer._std")


def _first_layer_key(weights: dict[str, torch.Tensor], prefix: str, in_dim: int) -> str:
    keys = [k for k in (f"{prefix}.weight", f"{prefix}.0.weight") if k in weights]
    if not keys or weights[keys[0]].shape[1] != in_dim:
        raise CheckpointError(f"the checkpoint has no layer '{prefix}' of input size {in_dim} to widen")
    return keys[0]


def _widen_normalizer(weights: dict[str, torch.Tensor], mean: torch.Tensor, std: torch.Tensor) -> None:
    new = {"obs_normalizer._mean": mean, "obs_normalizer._var": std ** 2, "obs_normalizer._std": std}
    for key in NORMALIZER_STATS:
        if key in weights:
            weights[key] = torch.cat([weights[key], new[key].reshape(1, -1).to(weights[key])], dim=1)


def _widen_columns(tensor: torch.Tensor, extra: int) -> torch.Tensor:
    return torch.cat([tensor, tensor.new_zeros(tensor.shape[0], extra)], dim=1)


def widen_teacher(data: dict, extra_mean: torch.Tensor, extra_std: torch.Tensor) -> dict:
    """The teacher checkpoint dict `data` with `len(extra_mean)` privileged inputs appended (their normalizer mean
    and std given); a new dict, `data` is left unchanged. CheckpointError if it is not a teacher of that form."""
    extra = int(extra_mean.numel())
    dims = dict(data["infos"]["obs_dims"])
    proprio, privileged = dims["policy"], dims["privileged"]
    actor, critic = dict(data["actor_state_dict"]), dict(data["critic_state_dict"])
    enc = _first_layer_key(actor, "encoder", privileged)
    crit = _first_layer_key(critic, "mlp", proprio + privileged)
    old_shapes = {tuple(actor[enc].shape): enc, tuple(critic[crit].shape): crit}
    actor[enc], critic[crit] = _widen_columns(actor[enc], extra), _widen_columns(critic[crit], extra)
    std = torch.clamp(extra_std, min=1e-2)   # a term that does not vary gets a unit-scale std, not a division by ~0
    _widen_normalizer(actor, extra_mean, std)
    _widen_normalizer(critic, extra_mean, std)
    out = {**data, "actor_state_dict": actor, "critic_state_dict": critic}
    if "optimizer_state_dict" in data:
        opt = data["optimizer_state_dict"]
        state, widened = {}, []
        for idx, s in opt["state"].items():
            shape = tuple(s["exp_avg"].shape) if "exp_avg" in s else None
            if shape in old_shapes:
                widened.append(old_shapes[shape])
                s = {k: (_widen_columns(v, extra) if v.dim() == 2 else v) for k, v in s.items()}
            state[idx] = s
        if sorted(widened) != sorted(old_shapes.values()):
            raise CheckpointError(f"the optimizer state's moments do not match the layers to widen ({widened})")
        out["optimizer_state_dict"] = {**opt, "state": state}
    infos = dict(data["infos"])
    infos["obs_dims"] = {**dims, "privileged": privileged + extra, "critic": dims["critic"] + extra}
    out["infos"] = infos
    return out
