"""On-policy distillation of the teacher into the student (Lee et al. 2020 Eq. 1; DAgger, Ross et al. 2011),
extending rsl_rl's `Distillation`:

- loss  w_a·‖ā − a‖² + w_l·‖l̄ − l‖², with ā the teacher's action and l̄ its privileged latent;
- `dagger`: the student acts; with `beta` > 0 each env-step takes the teacher's action with probability β,
  which decays linearly to 0 over `beta_decay_iterations` (β = 0: pure DAgger, rsl_rl's behaviour);
  `bc`: the teacher acts (behaviour cloning on the teacher's own states), same loss, samples and updates;
- the update runs the student's history encoder once over [the window before the rollout + the rollout] of
  each env (`StudentModel.act_sequence`), so every sample gets its full window and gradients reach all of it;
- under torchrun the gradients of every minibatch are averaged over the ranks (rsl_rl's bucketed all-reduce,
  `reduce_parameters`) before clipping, as rsl_rl's own update does; an update that replaces this one must
  do the same, or the ranks' students drift apart (tests/test_distributed.py checks they stay bitwise equal).
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.algorithms import Distillation

MODES = ("dagger", "bc")


class StudentDistillation(Distillation):
    """rsl_rl's Distillation with action + latent loss, DAgger/BC rollouts and a sequence update."""

    def __init__(self, student, teacher, storage, mode: str = "dagger", beta: float = 0.0,
                 beta_decay_iterations: int = 0, action_loss_weight: float = 1.0, latent_loss_weight: float = 1.0,
                 num_learning_epochs: int = 4, num_mini_batches: int = 5, learning_rate: float = 5e-4,
                 max_grad_norm: float | None = 1.0, device: str = "cpu", multi_gpu_cfg: dict | None = None,
                 **kwargs) -> None:
        if mode not in MODES:
            raise ValueError(f"distillation mode '{mode}' is unknown; valid: {list(MODES)}")
        super().__init__(student, teacher, storage, num_learning_epochs=num_learning_epochs, gradient_length=1,
                         learning_rate=learning_rate, max_grad_norm=max_grad_norm, device=device,
                         multi_gpu_cfg=multi_gpu_cfg)
        self.optimizer = torch.optim.Adam([p for p in student.parameters() if p.requires_grad], lr=learning_rate)
        self.mode, self.beta0, self.beta_decay_iterations = mode, beta, beta_decay_iterations
        self.action_loss_weight, self.latent_loss_weight = action_loss_weight, latent_loss_weight
        self.num_mini_batches = num_mini_batches
        self.history_source: Callable[[], torch.Tensor] | None = None
        """Returns the env's student history (N, history + 1, D) at a rollout's start (set by the runner)."""
        self.context: torch.Tensor | None = None
        self._rollout_err = torch.zeros(())
        self._rollout_count = 0

    @property
    def beta(self) -> float:
        """The teacher's share of the acting (DAgger's β) at this update."""
        if self.mode == "bc":
            return 1.0
        if self.beta_decay_iterations <= 0:
            return self.beta0
        return self.beta0 * max(0.0, 1.0 - self.num_updates / self.beta_decay_iterations)

    def act(self, obs: TensorDict) -> torch.Tensor:
        if self.storage.step == 0:   # a rollout starts: keep its window and re-prime the student's caches
            if self.history_source is None:
                raise RuntimeError("StudentDistillation.history_source is not set (the runner sets it)")
            self.context = self.history_source()
            self.student.prime(self.context[:, :-1])
        teacher_actions = self.teacher(obs).detach()
        student_actions = self.student(obs).detach()
        self._rollout_err = self._rollout_err + ((student_actions - teacher_actions) ** 2).mean()
        self._rollout_count += 1
        beta = self.beta
        if beta >= 1.0:
            actions = teacher_actions
        elif beta > 0.0:
            teach = torch.rand(teacher_actions.shape[0], 1, device=teacher_actions.device) < beta
            actions = torch.where(teach, teacher_actions, student_actions)
        else:
            actions = student_actions
        self.transition.actions = actions
        self.transition.privileged_actions = teacher_actions
        self.transition.observations = obs
        return actions

    def update(self) -> dict[str, float]:
        """`num_learning_epochs` passes over the rollout in `num_mini_batches` groups of envs."""
        self.num_updates += 1
        st, student = self.storage, self.student
        obs = st.observations                                       # (T, N, ...)
        frames = torch.cat([obs[g] for g in student.obs_groups], dim=-1).transpose(0, 1)   # (N, T, D)
        n, t = frames.shape[:2]
        h = student.history
        seq = torch.cat([self.context[:, :-1], frames], dim=1)       # the window before step 0, then the rollout
        starts = torch.zeros(n, h + t, dtype=torch.bool, device=frames.device)
        starts[:, h + 1:] = st.dones[:-1, :, 0].transpose(0, 1).to(torch.bool)   # after a done, a new episode
        target_a = st.privileged_actions.transpose(0, 1)            # (N, T, A)
        with torch.no_grad():
            target_l = self.teacher.privileged_latent(obs.flatten(0, 1)).view(t, n, -1).transpose(0, 1)
        sums = {"action": 0.0, "latent": 0.0}
        count = 0
        for _ in range(self.num_learning_epochs):
            for ids in torch.randperm(n).chunk(self.num_mini_batches):
                actions, latent = student.act_sequence(seq[ids], starts[ids])
                action_loss = nn.functional.mse_loss(actions, target_a[ids])
                latent_loss = nn.functional.mse_loss(latent, target_l[ids])
                loss = self.action_loss_weight * action_loss + self.latent_loss_weight * latent_loss
                self.optimizer.zero_grad()
                loss.backward()
                if self.is_multi_gpu:
                    self.reduce_parameters()
                if self.max_grad_norm:
                    nn.utils.clip_grad_norm_(student.parameters(), self.max_grad_norm)
                self.optimizer.step()
                sums["action"] += action_loss.item()
                sums["latent"] += latent_loss.item()
                count += 1
        logged = torch.tensor([sums["action"] / count, sums["latent"] / count,
                               float(self._rollout_err) / max(self._rollout_count, 1)], device=self.device)
        if self.is_multi_gpu:   # the logged losses are the means over all ranks
            torch.distributed.all_reduce(logged)
            logged /= self.gpu_world_size
        losses = {"action": float(logged[0]), "latent": float(logged[1]), "rollout_action_error": float(logged[2])}
        losses["beta"] = self.beta
        self._rollout_err, self._rollout_count = torch.zeros(()), 0
        st.clear()
        return losses
