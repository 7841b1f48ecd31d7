"""The digital twin's verdicts on recorded B' answers (twin.sh's NAME.twin.json files), as one Markdown table.
Usage: python docs/results/smollm2-driver/twin_table.py TWIN_FOLDER [OUT.md]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def twin(path: Path) -> dict | None:
    """One twin.sh evaluation: the model's own B' %, the % with rejected answers on the defaults, rejections by kind,
    wall hits before and after, and how many reverse answers the twin accepts (it rejects one that drives forward)."""
    if not path.is_file():
        return None
    ev = json.loads(path.read_text())
    v = ev["verified"]
    reverse = {p["prompt"] for p in ev["behaviours"]["reverse"]["prompts"]}
    rev = [p for p in v["prompts"] if p["prompt"] in reverse]
    return {"own": ev["improvement_pct"], "improvement": v["improvement_pct"], "rejected": v["rejected"],
            "reasons": v["reasons"], "own_wall_hits": sum(b["wall_hits"] for b in ev["behaviours"].values()),
            "wall_hits": sum(b["wall_hits"] for b in v["behaviours"].values()),
            "reverse_accepted": f"{sum(bool(p['ok']) for p in rev)}/{len(reverse)}"}


def table(folder: Path) -> str:
    lines = ["| answers | B' % | B' % with the twin | rejected (why) | wall hits | wall hits with the twin | "
             "reverse answers the twin accepts |", "|" + "---|" * 7]
    for f in sorted(folder.glob("*.twin.json")):
        t = twin(f)
        assert t is not None
        why = ", ".join(f"{n} {k}" for k, n in sorted(t["reasons"].items()))
        lines.append(f"| {f.name.removesuffix('.twin.json')} | {t['own']:+.1f} | {t['improvement']:+.1f} | "
                     f"{t['rejected']} ({why or '-'}) | {t['own_wall_hits']} | {t['wall_hits']} | {t['reverse_accepted']} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    text = table(Path(sys.argv[1]))
    if len(sys.argv) > 2:
        Path(sys.argv[2]).write_text(text)
    print(text)
