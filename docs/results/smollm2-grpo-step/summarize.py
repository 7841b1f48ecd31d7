"""The per-step split of run.sh's two grpo-mpc runs (fp32, bf16): mean seconds over the steps after the first.
Usage: python docs/results/smollm2-grpo-step/summarize.py RUN [OUT COMMIT]   (OUT: write OUT/table.md and
OUT/smollm2-grpo-step.json for rxr results-index)"""

from __future__ import annotations

import importlib.util
import json
import statistics
import sys
from pathlib import Path

_spec = importlib.util.spec_from_file_location("grpo_summary", Path(__file__).resolve().parent.parent / "smollm2-grpo" / "summarize.py")
assert _spec and _spec.loader
_grpo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_grpo)
wall_seconds = _grpo.wall_seconds

KEYS = ("step_seconds", "generation_seconds", "rollout_seconds", "update_seconds", "completion_length")
EXTRA = ("frac_reward_zero_std", "rewards/r_drive/mean")


def split(folder: Path) -> dict[str, float]:
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines() if line.strip()]
    rows = [r for r in rows if "step_seconds" in r][1:]  # the first step warms up
    if not rows:
        raise SystemExit(f"{folder}/metrics.jsonl has no step after the first; run run.sh with STEPS of 2 or more")
    means = {k: statistics.mean(r[k] for r in rows) for k in KEYS + EXTRA}
    # generation + scoring per answer token: the answers' lengths differ between runs, so compare per token too
    means["generation_seconds_per_token"] = statistics.mean(r["generation_seconds"] / r["completion_length"] for r in rows)
    return means | {"steps": len(rows)}


def main(run: Path, out: Path | None = None, commit: str = "") -> None:
    s = {p: split(run / p) for p in ("fp32", "bf16")}
    cpu = (run / "cpu.txt").read_text().strip().replace("\n", "; ") if (run / "cpu.txt").is_file() else "?"
    lines = [f"CPU: {cpu}", "", "| precision | steps averaged | step s | generation + scoring s | rollouts s | update s "
             "| answer tokens | generation s / token | share of groups whose 4 rewards are equal | R_drive mean |", "|---|---|---|---|---|---|---|---|---|---|"]
    for p, v in s.items():
        lines.append(f"| {p} | {v['steps']} | {v['step_seconds']:.1f} | {v['generation_seconds']:.1f} | "
                     f"{v['rollout_seconds']:.1f} | {v['update_seconds']:.1f} | {v['completion_length']:.0f} | "
                     f"{v['generation_seconds_per_token']:.3f} | {v['frac_reward_zero_std']:.2f} | "
                     f"{v['rewards/r_drive/mean']:.3f} |")
    r = {k: s["fp32"][k] / s["bf16"][k] for k in KEYS[:4] + ("generation_seconds_per_token",)}
    headline = (f"grpo-mpc step of SmolLM2-135M (4 answers, <= 160 tokens, Circle) on this CPU: fp32 "
                f"{s['fp32']['step_seconds']:.1f} s, bf16 {s['bf16']['step_seconds']:.1f} s ({r['step_seconds']:.2f}x; "
                f"generation per token {r['generation_seconds_per_token']:.2f}x, update {r['update_seconds']:.2f}x); rollouts "
                f"{100 * s['fp32']['rollout_seconds'] / s['fp32']['step_seconds']:.1f} % of an fp32 step")
    lines += ["", "fp32 / bf16 time ratio: " + ", ".join(f"{k.replace('_seconds', '').replace('_', ' ')} {v:.2f}x" for k, v in r.items()), "",
              headline]
    print("\n".join(lines))
    if out:
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text("\n".join(lines) + "\n")
        summary = {"commit": commit, "command": "bash docs/results/smollm2-grpo-step/run.sh", "headline": headline,
                   "split": s, "fp32_over_bf16": r,
                   "seconds": wall_seconds(run / "log.txt") if (run / "log.txt").is_file() else None}
        (out / "smollm2-grpo-step.json").write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None, *sys.argv[3:4])
