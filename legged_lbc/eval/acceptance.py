"""The rough teacher's acceptance rows (issue #21) as data, and their checks: every (row, protocol) on fresh seeded
episodes. `benchmark.py teacher` checks a training with them; a run's greedy soup is scored on them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from legged_lbc.config import ConfigError
from legged_lbc.env import LeggedEnv
from legged_lbc.env_config import EnvConfig
from legged_lbc.eval.compare import PROTOCOLS
from legged_lbc.eval.evaluation import eval_env_config, evaluate
from legged_lbc.learning.policy import load_policy

WALKS = "walks"
"""The threshold of the flat row: the walking criterion (`EvalResult.walks()`), not a success rate."""


@dataclass(frozen=True)
class AcceptanceRow:
    name: str
    terrain: str
    thresholds: dict[str, float | str]
    """Protocol ('randomized', 'nominal') → lowest success rate, or WALKS."""


ACCEPTANCE_ROWS = (
    AcceptanceRow("hills 1.0", "hills:amplitude=1.0,roughness=0.03,frequency=0.6",
                  {"nominal": 0.9, "randomized": 0.75}),
    AcceptanceRow("steps 0.10", "steps:width=0.3,height=0.10", {"nominal": 0.95, "randomized": 0.95}),
    AcceptanceRow("stairs 0.12 up", "stairs:step_height=0.12,step_width=0.3,direction=up",
                  {"nominal": 0.95, "randomized": 0.95}),
    AcceptanceRow("stairs 0.12 down", "stairs:step_height=0.12,step_width=0.3,direction=down",
                  {"nominal": 0.95, "randomized": 0.95}),
    AcceptanceRow("flat", "flat", {"nominal": WALKS}),
)
"""The rough teacher's acceptance rows (issue #21), every (row, protocol) a check that must hold."""


def select_rows(names: list[str] | None) -> tuple[AcceptanceRow, ...]:
    """The table, or the rows named (ConfigError naming an unknown one)."""
    if not names:
        return ACCEPTANCE_ROWS
    known = {r.name: r for r in ACCEPTANCE_ROWS}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"unknown acceptance row(s) {unknown}; rows: {list(known)}")
    return tuple(known[n] for n in names)


def evaluate_rows(policy: str | Callable, env_cfg: EnvConfig, rows: tuple[AcceptanceRow, ...], episodes: int,
                  seconds: float, seed: int) -> list[dict]:
    """Every (row, protocol) check on fresh seeded episodes: success rate, whether it holds, the metrics.
    `policy` is a policy callable or a checkpoint file (loaded for each check's env)."""
    out = []
    for row in rows:
        for protocol, threshold in row.thresholds.items():
            env = LeggedEnv(eval_env_config(env_cfg, episodes, seconds, seed, row.terrain, PROTOCOLS[protocol]))
            try:
                r = evaluate(env, load_policy(policy, env) if isinstance(policy, (str, Path)) else policy, seconds)
            finally:
                env.close()
            holds = r.walks() if threshold == WALKS else r.success_rate >= threshold
            out.append({"row": row.name, "protocol": protocol, "terrain": row.terrain, "threshold": threshold,
                        "success_rate": r.success_rate, "holds": bool(holds), "metrics": r.as_dict()})
    return out
