"""The student as an RL actor: PPO with the teacher's critic (asymmetric actor-critic; AggreVaTe-style with the
critic frozen and λ = 0), extending rsl_rl's `PPO` (its rollout, time-out bootstrapping, GAE and loss math):

- the actor is the `StudentModel` with a Gaussian head; it acts streaming (the TCN's per-layer caches, re-primed
  from the env's history at each rollout's start) and the critic sees the privileged `critic` group;
- the update runs over whole-env minibatches: one `act_sequence` pass over [the window before the rollout + the
  rollout] per env (as `StudentDistillation.update`), never a stored window per sample; rsl_rl's update shuffles
  single time steps, which a sequence encoder cannot use;
- the critic is the teacher's (an MLP on privileged observations) or, in the target world (`target_world.py`), a
  sequence model on the student's own history (`act_sequence`, primed and streamed like the actor);
- `critic_mode`: `frozen` (the critic does not learn, nor its observation normalizer) or `finetune`;
- the critic is checked first: each iteration measures its explained variance on the fresh roll-in (before the
  update) and, until it reaches `warmup_ev` (or `warmup_max_iterations` pass), only the critic learns, on
  λ = `warmup_lam` returns; then the actor learns with the configured λ;
- an imitation term w·‖μ − ā‖² toward the teacher's actions, w annealing linearly from `imitation_weight` to 0
  over `imitation_anneal_iterations` actor updates;
- an anchor term w·‖μ − μ₀‖² toward the actions of the student the run started from (a frozen copy, `anchor`,
  on the same sequences), constant `anchor_weight`: what a deployed robot has in place of a teacher, so that
  skills its rewards cannot see (in the target world: foot clearance on stairs) are not unlearned;
- under torchrun the gradients are averaged over the ranks (rsl_rl's bucketed all-reduce) before clipping.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage
from rsl_rl.utils import reduce_gradients_in_buckets, resolve_class, resolve_obs_groups

CRITIC_MODES = ("frozen", "finetune")


def explained_variance(values: torch.Tensor, returns: torch.Tensor) -> float:
    """1 − Var(returns − values) / Var(returns): 1 for a perfect critic, 0 for a constant one, < 0 for worse."""
    var = returns.var()
    return float(1.0 - (returns - values).var() / var) if var > 0 else float("nan")


class StudentPPO(PPO):
    """PPO for the sequence student with the teacher's critic, a critic warm-up and an annealed imitation term."""

    def __init__(self, actor: nn.Module, critic: nn.Module, storage: RolloutStorage, teacher: nn.Module | None = None,
                 critic_mode: str = "frozen", critic_learning_rate: float = 3e-4, warmup_ev: float = 0.5,
                 warmup_max_iterations: int = 20, warmup_lam: float = 0.95, imitation_weight: float = 1.0,
                 imitation_anneal_iterations: int = 100, anchor_weight: float = 0.0, learning_rate: float = 1e-4,
                 **ppo_kwargs) -> None:
        if critic_mode not in CRITIC_MODES:
            raise ValueError(f"critic_mode '{critic_mode}' is unknown; valid: {list(CRITIC_MODES)}")
        super().__init__(actor, critic, storage, learning_rate=learning_rate, **ppo_kwargs)
        self.teacher = teacher.to(self.device).eval() if teacher is not None else None
        if self.teacher is not None:
            self.teacher.requires_grad_(False)
        self.critic_mode, self.critic_learning_rate = critic_mode, critic_learning_rate
        self.warmup_ev, self.warmup_max_iterations, self.warmup_lam = warmup_ev, warmup_max_iterations, warmup_lam
        self.policy_lam = self.lam
        self.imitation_weight0, self.imitation_anneal_iterations = imitation_weight, imitation_anneal_iterations
        self.anchor_weight = anchor_weight
        self.anchor: nn.Module | None = None
        """The frozen start student of the anchor term (set by the runner when `anchor_weight` > 0)."""
        self.optimizer = torch.optim.Adam([
            {"params": [p for p in actor.parameters() if p.requires_grad], "lr": learning_rate},
            {"params": list(critic.parameters()), "lr": critic_learning_rate}])
        self.warmup_iterations = 0
        """Critic-only iterations done so far."""
        self.warmed_up = warmup_max_iterations <= 0
        self.actor_updates = 0
        """Updates that changed the actor (the imitation weight's clock)."""
        self.last_ev = float("nan")
        self.history_source: Callable[[], torch.Tensor] | None = None
        """Returns the env's student history (N, history + 1, D) at a rollout's start (set by the runner)."""
        self.context: torch.Tensor | None = None
        self.sequence_critic = hasattr(critic, "act_sequence")
        if self.sequence_critic and list(critic.obs_groups) != list(actor.obs_groups):
            raise ValueError(f"a sequence critic must read the actor's groups {actor.obs_groups}, not {critic.obs_groups}")

    # ------------------------------------------------------------------ schedule
    @property
    def imitation_weight(self) -> float:
        """The imitation term's weight at the next actor update (linear to 0; no anneal if the iterations ≤ 0)."""
        if self.teacher is None:
            return 0.0
        if self.imitation_anneal_iterations <= 0:
            return self.imitation_weight0
        return self.imitation_weight0 * max(0.0, 1.0 - self.actor_updates / self.imitation_anneal_iterations)

    @property
    def critic_learns(self) -> bool:
        return not self.warmed_up or self.critic_mode == "finetune"

    # ------------------------------------------------------------------ rollout
    def act(self, obs: TensorDict) -> torch.Tensor:
        if self.storage.step == 0:   # a rollout starts: keep its window and re-prime the student's caches
            if self.history_source is None:
                raise RuntimeError("StudentPPO.history_source is not set (the runner sets it)")
            self.context = self.history_source()
            self.actor.prime(self.context[:, :-1])
            if self.sequence_critic:
                self.critic.prime(self.context[:, :-1])
        return super().act(obs)

    def compute_returns(self, obs: TensorDict) -> None:
        """GAE with λ = `warmup_lam` while the critic warms up, the configured λ after; then the critic's explained
        variance on this roll-in (returns at λ = `warmup_lam`, before any update on it)."""
        st = self.storage
        self.lam = self.warmup_lam
        super().compute_returns(obs)
        self.last_ev = explained_variance(st.values, st.returns)
        if self.warmed_up and self.policy_lam != self.warmup_lam:
            self.lam = self.policy_lam
            super().compute_returns(obs)

    # ------------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        """Critic-only while warming up, else PPO on the actor (and the critic if fine-tuned); whole-env
        minibatches, `num_learning_epochs` passes."""
        st, actor = self.storage, self.actor
        warming = not self.warmed_up
        n, t = st.num_envs, st.num_transitions_per_env
        obs = st.observations
        frames = torch.cat([obs[g] for g in actor.obs_groups], dim=-1).transpose(0, 1)          # (N, T, D)
        h = actor.history
        seq = torch.cat([self.context[:, :-1], frames], dim=1)
        starts = torch.zeros(n, h + t, dtype=torch.bool, device=frames.device)
        starts[:, h + 1:] = st.dones[:-1, :, 0].transpose(0, 1).to(torch.bool)

        def per_env(x: torch.Tensor) -> torch.Tensor:   # (T, N, ...) → (N, T, ...)
            return x.transpose(0, 1)

        actions, old_logp = per_env(st.actions), per_env(st.actions_log_prob)[..., 0]
        old_params = tuple(per_env(p) for p in st.distribution_params)
        advantages, returns, values = (per_env(x)[..., 0] for x in (st.advantages, st.returns, st.values))
        critic_in = {g: per_env(obs[g]) for g in self.critic.obs_groups}                        # (N, T, D_g)
        w_imit = 0.0 if warming else self.imitation_weight
        target = anchor = None
        if w_imit > 0.0:
            with torch.no_grad():
                target = per_env(self.teacher(obs.flatten(0, 1)).view(t, n, -1))
        if self.anchor_weight > 0.0 and not warming:
            if self.anchor is None:
                raise RuntimeError("StudentPPO.anchor is not set (anchor_weight > 0: the runner sets the start student)")
            with torch.no_grad():
                anchor = self.anchor.act_sequence(seq, starts)[0]
        sums = {"value": 0.0, "surrogate": 0.0, "entropy": 0.0, "imitation": 0.0, "anchor": 0.0, "kl": 0.0}
        count = 0
        for _ in range(self.num_learning_epochs):
            for ids in torch.randperm(n, device=frames.device).chunk(self.num_mini_batches):
                loss = torch.zeros((), device=frames.device)
                if self.critic_learns:
                    v = self._values(critic_in, seq, starts, ids)
                    value_loss = self._value_loss(v, values[ids], returns[ids])
                    loss = loss + self.value_loss_coef * value_loss
                    sums["value"] += value_loss.item()
                if not warming:
                    mean, _ = actor.act_sequence(seq[ids], starts[ids])
                    actor.update_distribution(mean)
                    logp, entropy = actor.get_output_log_prob(actions[ids]), actor.output_entropy
                    with torch.no_grad():
                        kl = actor.get_kl_divergence(tuple(p[ids] for p in old_params),
                                                     actor.output_distribution_params).mean()
                    self._adapt_learning_rate(kl)
                    ratio = torch.exp(logp - old_logp[ids])
                    adv = advantages[ids]
                    surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1 - self.clip_param, 1 + self.clip_param)).mean()
                    loss = loss + surrogate - self.entropy_coef * entropy.mean()
                    if target is not None:
                        imitation = nn.functional.mse_loss(mean, target[ids])
                        loss = loss + w_imit * imitation
                        sums["imitation"] += imitation.item()
                    if anchor is not None:
                        anchor_loss = nn.functional.mse_loss(mean, anchor[ids])
                        loss = loss + self.anchor_weight * anchor_loss
                        sums["anchor"] += anchor_loss.item()
                    sums["surrogate"] += surrogate.item()
                    sums["entropy"] += entropy.mean().item()
                    sums["kl"] += kl.item()
                self.optimizer.zero_grad()
                loss.backward()
                if self.is_multi_gpu:
                    self.reduce_parameters()
                nn.utils.clip_grad_norm_(actor.parameters(), self.max_grad_norm)
                nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
                self.optimizer.step()
                count += 1
        if self.critic_learns:   # the critic's observation normalizer is frozen with it
            self.critic.update_normalization(obs.flatten(0, 1))
        losses = {k: v / count for k, v in sums.items()}
        losses = self._mean_over_ranks({**losses, "critic_explained_variance": self.last_ev})
        losses.update(critic_warmup=float(warming), imitation_weight=w_imit)
        if warming:
            self.warmup_iterations += 1
            self.warmed_up = (losses["critic_explained_variance"] >= self.warmup_ev
                              or self.warmup_iterations >= self.warmup_max_iterations)
        else:
            self.actor_updates += 1
        st.clear()
        return losses

    def _values(self, critic_in: dict[str, torch.Tensor], seq: torch.Tensor, starts: torch.Tensor,
                ids: torch.Tensor) -> torch.Tensor:
        """(B, T) values of the minibatch's envs: one sequence pass (history critic) or per sample (MLP critic)."""
        if self.sequence_critic:
            return self.critic.act_sequence(seq[ids], starts[ids])[0][..., 0]
        rows = {g: x[ids].flatten(0, 1) for g, x in critic_in.items()}
        batch = TensorDict(rows, batch_size=[next(iter(rows.values())).shape[0]])
        return self.critic(batch).view(len(ids), -1)

    def _value_loss(self, v: torch.Tensor, old_v: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
        """rsl_rl's (clipped) value loss."""
        if not self.use_clipped_value_loss:
            return (returns - v).pow(2).mean()
        clipped = old_v + (v - old_v).clamp(-self.clip_param, self.clip_param)
        return torch.max((v - returns).pow(2), (clipped - returns).pow(2)).mean()

    def _adapt_learning_rate(self, kl: torch.Tensor) -> None:
        """rsl_rl's adaptive schedule (KL target `desired_kl`), on the actor's learning rate only; rank 0 decides."""
        if self.desired_kl is None or self.schedule != "adaptive":
            return
        if self.is_multi_gpu:
            kl = kl.clone()
            torch.distributed.all_reduce(kl)
            kl /= self.gpu_world_size
        if self.gpu_global_rank == 0:
            if kl > self.desired_kl * 2.0:
                self.learning_rate = max(1e-5, self.learning_rate / 1.5)
            elif 0.0 < kl < self.desired_kl / 2.0:
                self.learning_rate = min(1e-2, self.learning_rate * 1.5)
        if self.is_multi_gpu:
            lr = torch.tensor(self.learning_rate, device=self.device)
            torch.distributed.broadcast(lr, src=0)
            self.learning_rate = lr.item()
        self.optimizer.param_groups[0]["lr"] = self.learning_rate

    def _mean_over_ranks(self, values: dict[str, float]) -> dict[str, float]:
        """The logged figures (and the warm-up decision) as means over all ranks, so every rank decides alike."""
        if not self.is_multi_gpu:
            return values
        x = torch.tensor(list(values.values()), device=self.device, dtype=torch.float64)
        torch.distributed.all_reduce(x)
        return dict(zip(values, (x / self.gpu_world_size).tolist()))

    def reduce_parameters(self) -> None:
        """Average the actor's and critic's gradients over the ranks (frozen parameters have none)."""
        params = [p for m in (self.actor, self.critic) for p in m.parameters() if p.grad is not None]
        reduce_gradients_in_buckets(params, self.gpu_world_size, self.grad_reduce_bucket_mb)

    # ------------------------------------------------------------------ state
    def train_mode(self) -> None:
        super().train_mode()
        if self.teacher is not None:
            self.teacher.eval()

    def save(self) -> dict:
        """The student (weights key of a student checkpoint), the critic, the teacher and the optimizer, and the
        schedule (plain data)."""
        saved = {"student_state_dict": self._raw_actor.state_dict(),
                 "critic_state_dict": self._raw_critic.state_dict(),
                 "optimizer_state_dict": self.optimizer.state_dict(),
                 "rl_state": {"warmup_iterations": self.warmup_iterations, "warmed_up": self.warmed_up,
                              "actor_updates": self.actor_updates, "learning_rate": self.learning_rate}}
        if self.teacher is not None:
            saved["teacher_state_dict"] = self.teacher.state_dict()
        return saved

    def load(self, loaded: dict, load_cfg: dict | None, strict: bool) -> bool:
        """Resume (all of `save`) by default; `load_cfg` picks parts: student, critic, teacher, optimizer, iteration."""
        cfg = load_cfg or {"student": True, "critic": True, "teacher": True, "optimizer": True, "iteration": True}
        if cfg.get("student"):
            self._raw_actor.load_state_dict(loaded["student_state_dict"], strict=strict)
        if cfg.get("critic"):
            self._raw_critic.load_state_dict(loaded["critic_state_dict"], strict=strict)
        if cfg.get("teacher") and self.teacher is not None:
            self.teacher.load_state_dict(loaded["teacher_state_dict"], strict=strict)
        if cfg.get("optimizer"):
            self.optimizer.load_state_dict(loaded["optimizer_state_dict"])
            state = loaded.get("rl_state") or {}
            self.warmup_iterations = int(state.get("warmup_iterations", 0))
            self.warmed_up = bool(state.get("warmed_up", self.warmed_up))
            self.actor_updates = int(state.get("actor_updates", 0))
            self.learning_rate = float(state.get("learning_rate", self.optimizer.param_groups[0]["lr"]))
        return bool(cfg.get("iteration", False))

    def broadcast_parameters(self) -> None:
        super().broadcast_parameters()
        if self.teacher is not None:
            for tensor in self.teacher.state_dict().values():
                torch.distributed.broadcast(tensor, src=0)

    @staticmethod
    def construct_algorithm(obs: TensorDict, env, cfg: dict, device: str) -> "StudentPPO":
        """rsl_rl's construction: the actor on `actor`, the critic on `critic`, the teacher on `teacher` (optional)."""
        alg_class, alg_cfg = resolve_class(cfg["algorithm"])
        sets = ["actor", "critic"] + (["teacher"] if cfg.get("teacher") else [])
        cfg["obs_groups"] = resolve_obs_groups(obs, cfg["obs_groups"], sets)
        models = {}
        for name in sets:
            cls, model_cfg = resolve_class(cfg[name])
            models[name] = cls(obs, cfg["obs_groups"], name, 1 if name == "critic" else env.num_actions,
                               **model_cfg).to(device)
        storage = RolloutStorage("rl", env.num_envs, cfg["num_steps_per_env"], obs, [env.num_actions], device)
        return alg_class(models["actor"], models["critic"], storage, teacher=models.get("teacher"), device=device,
                         **alg_cfg, multi_gpu_cfg=cfg["multi_gpu"])
