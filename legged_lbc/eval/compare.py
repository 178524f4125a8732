"""Several policies side by side on the same seeded episodes: one evaluation per (terrain, protocol, policy),
a JSON-able result and a markdown table (rows: terrain and protocol; columns: policies)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from legged_lbc.eval.evaluation import PUSH_DURATION_S, EvalResult
from legged_lbc.eval.policies import evaluate_policy, policy_env_config

PROTOCOLS = {"randomized": False, "nominal": True}
"""Evaluation protocol → `nominal` flag (docs/design.md §9)."""


def compare_policies(policies: list[str], terrains: list[str], protocols: list[str], episodes: int, seconds: float,
                     seed: int, command: tuple[float, float, float] | None = None, push: float = 0.0,
                     hold_heading: bool = True, overrides: list[str] | None = None,
                     push_duration_s: float = PUSH_DURATION_S,
                     on_result: Callable[[str, str, str, EvalResult], None] | None = None) -> dict:
    """{"policies": [...], "results": [{terrain, protocol, policy, metrics}, ...]}; every policy runs in its own
    checkpoint's env config with the same seed, so the episodes (tiles, commands, initial states) are the same.
    An `.onnx` policy runs through the deploy runner with nominal dynamics (`eval/policies.py`): under the randomized
    protocol its cell is left out."""
    results = []
    for terrain in terrains:
        for protocol in protocols:
            for path in policies:
                env_cfg = policy_env_config(path, overrides)
                if env_cfg is None and not PROTOCOLS[protocol]:
                    continue
                r = evaluate_policy(path, env_cfg, episodes, seconds, seed, terrain=terrain, command=command,
                                    push=push, hold_heading=hold_heading, nominal=PROTOCOLS[protocol],
                                    push_duration_s=push_duration_s)
                results.append({"terrain": terrain, "protocol": protocol, "policy": path, "metrics": r.as_dict(),
                                "walks": r.walks()})
                if on_result is not None:
                    on_result(terrain, protocol, path, r)
    return {"policies": list(policies), "episodes": episodes, "seconds": seconds, "seed": seed, "results": results}


def policy_labels(paths: list[str]) -> list[str]:
    """Short column labels: the file names, with their folder where two files share a name."""
    names = [Path(p).name for p in paths]
    return [f"{Path(p).parent.name}/{n}" if names.count(n) > 1 else n for p, n in zip(paths, names)]


def _cell(entry: dict) -> str:
    m = entry["metrics"]
    if "terrain" in m:   # terrain: success, with falls
        return f"{m['success_rate']:.2f} (falls {m['fall_rate']:.2f})"
    mark = "walks" if entry["walks"] else "no"
    return (f"{m['success_rate']:.2f}; lin {m['mean_lin_vel_error']:.3f}, yaw {m['mean_yaw_rate_error']:.3f}, "
            f"falls {m['fall_rate']:.2f} ({mark})")


def markdown_table(report: dict) -> str:
    """Rows (terrain, protocol), columns the policies; terrain cells: success (falls); flat: success, tracking
    errors, falls and whether the walking criterion holds."""
    names = policy_labels(report["policies"])
    lines = ["| terrain | protocol | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    rows: dict[tuple[str, str], dict[str, str]] = {}
    for e in report["results"]:
        rows.setdefault((e["terrain"], e["protocol"]), {})[e["policy"]] = _cell(e)
    for (terrain, protocol), cells in rows.items():
        lines.append(f"| `{terrain}` | {protocol} | " + " | ".join(cells.get(p, "") for p in report["policies"]) + " |")
    return "\n".join(lines) + "\n"
