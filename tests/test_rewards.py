"""Reward terms, one by one, on hand-built states whose expected values are worked out by hand."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from legged_lbc.config import ConfigError
from legged_lbc.env_config import RewardConfig
from legged_lbc.mdp.rewards import REWARD_TERMS, RewardContext, RewardTerms
from legged_lbc.sim.state import RobotState

N, A = 3, 12   # envs, action size
E = math.e

STATE_FIELDS = {f.name for f in dataclasses.fields(RobotState)}


def make_ctx(cfg: RewardConfig | None = None, **fields) -> RewardContext:
    """A RewardContext for N upright, motionless envs at the default pose, with no contacts and no commands.

    Keyword arguments override single fields, of the RobotState (e.g. `lin_vel_b=...`) or of the context
    (e.g. `commands=...`); lists are turned into arrays.
    """
    fields = {k: np.asarray(v) for k, v in fields.items()}
    unknown = set(fields) - STATE_FIELDS - {f.name for f in dataclasses.fields(RewardContext)}
    assert not unknown, f"not a RobotState or RewardContext field: {unknown}"
    z3, z12, no4 = np.zeros((N, 3)), np.zeros((N, 12)), np.zeros((N, 4), bool)
    state = dict(
        base_pos=np.tile([0.0, 0.0, 0.5], (N, 1)), base_quat=np.tile([1.0, 0.0, 0.0, 0.0], (N, 1)),
        base_rot=np.tile(np.eye(3), (N, 1, 1)), lin_vel_w=z3, lin_vel_b=z3, ang_vel_b=z3,
        gravity_b=np.tile([0.0, 0.0, -1.0], (N, 1)), q=z12, qd=z12, torque=z12,
        foot_force_w=np.zeros((N, 4, 3)), foot_contact=no4, thigh_contact=no4, shank_contact=no4,
        base_contact=np.zeros(N, bool),
    )
    state.update({k: v for k, v in fields.items() if k in STATE_FIELDS})
    ctx = dict(
        state=RobotState(**state), commands=z3, actions=np.zeros((N, A)), last_actions=np.zeros((N, A)),
        last_last_actions=np.zeros((N, A)), foot_clearance=np.zeros((N, 4)), swing=no4,
        command_is_zero=np.zeros(N, bool), terminated=np.zeros(N, bool), default_q=np.zeros(12),
        cfg=cfg or RewardConfig(),
    )
    ctx.update({k: v for k, v in fields.items() if k not in STATE_FIELDS})
    return RewardContext(**ctx)


def term(name: str, ctx: RewardContext) -> np.ndarray:
    """Evaluate a term through the registry; every term gives one finite value per env."""
    out = REWARD_TERMS[name](ctx)
    assert out.shape == (N,) and np.all(np.isfinite(out)), (name, out)
    return out


def rows(*entries: dict[int, float], width: int = 12) -> np.ndarray:
    """(N, width) array, zero except the given {column: value} entries of each row."""
    out = np.zeros((len(entries), width))
    for i, entry in enumerate(entries):
        for j, v in entry.items():
            out[i, j] = v
    return out


def test_every_term_is_tested_here():
    assert set(REWARD_TERMS) == {
        "lin_vel_tracking", "ang_vel_tracking", "lin_vel_z", "ang_vel_xy", "orientation", "torques",
        "joint_vel", "action_rate", "action_smoothness", "foot_clearance", "body_collision", "stand_still",
        "termination"}


# ---------------------------------------------------------------- tracking

def test_lin_vel_tracking():
    # errors |v*_xy − v_xy|²: 0, 0.5² = 0.25, 0.5² + 0.5² = 0.5 → exp(0), exp(−1), exp(−2) with σ = 0.25.
    # v_z, the yaw command and the world-frame velocity play no part.
    ctx = make_ctx(commands=[[1.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.5, 0.5, 0.0]],
                   lin_vel_b=[[1.0, 0.0, 3.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]],
                   lin_vel_w=[[9.0, 9.0, 9.0]] * N)
    np.testing.assert_allclose(term("lin_vel_tracking", ctx), [1.0, 1 / E, E ** -2])
    # σ = 0.5 halves the exponents
    wide = make_ctx(RewardConfig(tracking_sigma=0.5), commands=ctx.commands, lin_vel_b=ctx.state.lin_vel_b)
    np.testing.assert_allclose(term("lin_vel_tracking", wide), [1.0, E ** -0.5, 1 / E])


def test_ang_vel_tracking():
    # yaw-rate errors 0, 0.5, 1.0 → squared 0, 0.25, 1 → exp(0), exp(−1), exp(−4); roll/pitch rates ignored
    ctx = make_ctx(commands=[[1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -0.5]],
                   ang_vel_b=[[2.0, -2.0, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0, 0.5]])
    np.testing.assert_allclose(term("ang_vel_tracking", ctx), [1.0, 1 / E, E ** -4])


# ---------------------------------------------------------------- base motion

def test_lin_vel_z():
    ctx = make_ctx(lin_vel_b=[[1.0, 2.0, 0.5], [0.0, 0.0, -2.0], [3.0, 0.0, 0.0]])
    np.testing.assert_allclose(term("lin_vel_z", ctx), [0.25, 4.0, 0.0])


def test_ang_vel_xy():
    ctx = make_ctx(ang_vel_b=[[3.0, 4.0, 10.0], [0.0, -1.0, 0.0], [0.0, 0.0, 5.0]])
    np.testing.assert_allclose(term("ang_vel_xy", ctx), [25.0, 1.0, 0.0])


def test_orientation():
    # upright; rolled 30° (gravity (0, sin 30°, −cos 30°): 0.5² = 0.25); pitched so gravity is (0.6, 0, −0.8)
    ctx = make_ctx(gravity_b=[[0.0, 0.0, -1.0], [0.0, 0.5, -math.sqrt(3) / 2], [0.6, 0.0, -0.8]])
    np.testing.assert_allclose(term("orientation", ctx), [0.0, 0.25, 0.36])


# ---------------------------------------------------------------- joints and actions

def test_torques():
    # 12 joints at 2 N·m → 12 × 4 = 48; 3 and −4 N·m → 9 + 16 = 25; none → 0
    ctx = make_ctx(torque=np.stack([np.full(12, 2.0), rows({0: 3.0, 7: -4.0})[0], np.zeros(12)]))
    np.testing.assert_allclose(term("torques", ctx), [48.0, 25.0, 0.0])


def test_joint_vel():
    # 12 × 1² = 12; four joints at 0.5 → 4 × 0.25 = 1; one at −2 → 4
    ctx = make_ctx(qd=rows({j: 1.0 for j in range(12)}, {0: 0.5, 1: 0.5, 2: 0.5, 3: 0.5}, {11: -2.0}))
    np.testing.assert_allclose(term("joint_vel", ctx), [12.0, 1.0, 4.0])


def test_action_rate():
    # Δa = 1 on 12 joints → 12; no change → 0; 0.5 − (−0.5) = 1 on one joint → 1. Older actions unused.
    ctx = make_ctx(actions=rows({j: 1.0 for j in range(A)}, {0: 0.3}, {4: 0.5}),
                   last_actions=rows({}, {0: 0.3}, {4: -0.5}),
                   last_last_actions=np.full((N, A), 7.0))
    np.testing.assert_allclose(term("action_rate", ctx), [12.0, 0.0, 1.0])


def test_action_smoothness():
    # a − 2a' + a'': a steady ramp 0, 1, 2 → 0 (while action_rate would be 12);
    # 1, 0, 1 on one joint → (1 − 0 + 1)² = 4; a jump to 0.5 from rest on all joints → 12 × 0.25 = 3
    ctx = make_ctx(actions=np.stack([np.full(A, 2.0), rows({2: 1.0})[0], np.full(A, 0.5)]),
                   last_actions=np.stack([np.full(A, 1.0), np.zeros(A), np.zeros(A)]),
                   last_last_actions=np.stack([np.zeros(A), rows({2: 1.0})[0], np.zeros(A)]))
    np.testing.assert_allclose(term("action_smoothness", ctx), [0.0, 4.0, 3.0])


# ---------------------------------------------------------------- feet, contacts, stance, termination

def test_foot_clearance():
    # threshold 0.08 m. env 0: two swing feet, one above (0.10) → 1/2; the high stance feet do not count.
    # env 1: no foot in swing → 0 (not a division by zero). env 2: all four swing, three above → 3/4.
    ctx = make_ctx(foot_clearance=[[0.10, 0.05, 0.20, 0.20], [0.30, 0.30, 0.30, 0.30], [0.09, 0.081, 0.079, 0.5]],
                   swing=[[True, True, False, False], [False] * 4, [True] * 4])
    np.testing.assert_allclose(term("foot_clearance", ctx), [0.5, 0.0, 0.75])
    # a higher threshold (0.15 m): only env 2's 0.5 m foot is clear → 1/4
    high = make_ctx(RewardConfig(foot_clearance_height=0.15), foot_clearance=ctx.foot_clearance, swing=ctx.swing)
    np.testing.assert_allclose(term("foot_clearance", high), [0.0, 0.0, 0.25])


def test_body_collision():
    # thighs + shanks touching: 1 + 2 = 3; none → 0 (feet and base contacts are not counted); all 4 thighs → 4
    ctx = make_ctx(thigh_contact=[[True, False, False, False], [False] * 4, [True] * 4],
                   shank_contact=[[True, True, False, False], [False] * 4, [False] * 4],
                   foot_contact=np.ones((N, 4), bool), base_contact=np.ones(N, bool))
    np.testing.assert_allclose(term("body_collision", ctx), [3.0, 0.0, 4.0])


def test_stand_still():
    # |q − q_default| summed, only while the command is zero: 0.1 + 0.2 = 0.3; moving command → 0; at default → 0
    default = np.tile([0.0, 0.6, -1.2], 4)
    ctx = make_ctx(default_q=default, command_is_zero=[True, False, True],
                   q=default + rows({1: 0.1, 5: -0.2}, {1: 0.5}, {}))
    np.testing.assert_allclose(term("stand_still", ctx), [0.3, 0.0, 0.0], atol=1e-12)


def test_termination():
    out = term("termination", make_ctx(terminated=[True, False, True]))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [1.0, 0.0, 1.0])


# ---------------------------------------------------------------- the weighted sum

def test_reward_terms_weight_times_dt_summed_and_zero_weights_dropped():
    cfg = RewardConfig(weights={"lin_vel_tracking": 1.0, "torques": -0.001, "termination": -10.0, "joint_vel": 0.0})
    rt = RewardTerms(cfg, dt=0.02)
    assert set(rt.weights) == {"lin_vel_tracking", "torques", "termination"}
    # tracking: error 0.25 in env 0 → e⁻¹, others 1; torques: env 1 has 12 × 10² = 1200; env 2 terminates.
    # joint velocities are large everywhere but weighted 0.
    ctx = make_ctx(cfg, commands=[[0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                   torque=np.stack([np.zeros(12), np.full(12, 10.0), np.zeros(12)]),
                   terminated=[False, False, True], qd=np.full((N, 12), 100.0))
    total, terms = rt.compute(ctx)
    assert set(terms) == {"lin_vel_tracking", "torques", "termination"}
    np.testing.assert_allclose(terms["lin_vel_tracking"], [0.02 / E, 0.02, 0.02])      # 1 × 0.02 × value
    np.testing.assert_allclose(terms["torques"], [0.0, -0.024, 0.0])                   # −0.001 × 0.02 × 1200
    np.testing.assert_allclose(terms["termination"], [0.0, 0.0, -0.2])                 # −10 × 0.02 × 1
    np.testing.assert_allclose(total, [0.02 / E, 0.02 - 0.024, 0.02 - 0.2])


def test_reward_terms_all_zero_weights_give_zero_reward():
    rt = RewardTerms(RewardConfig(weights={"torques": 0.0}), dt=0.02)
    total, terms = rt.compute(make_ctx(torque=np.ones((N, 12))))
    assert terms == {}
    np.testing.assert_array_equal(total, np.zeros(N))


@pytest.mark.parametrize("typo, closest", [("lin_vel_traking", "lin_vel_tracking"), ("torque", "torques"),
                                           ("action_smooth", "action_smoothness")])
def test_unknown_reward_term_names_the_closest_valid_one(typo, closest):
    with pytest.raises(ConfigError, match=rf"'rewards\.weights\.{typo}'; did you mean '{closest}'\?"):
        RewardTerms(RewardConfig(weights={"torques": -1e-4, typo: 1.0}), dt=0.02)
