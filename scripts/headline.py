"""The README's headline table, rendered from the pretrained models' manifest.

    python scripts/headline.py            # print the table
    python scripts/headline.py --write    # put it in README.md between the headline markers
    python scripts/headline.py --check    # exit 1 when README.md's table is stale

One row per policy a model was evaluated with (fleet/pretrained/manifest.json, written by
scripts/make_pretrained.py): the plain argmax and, where the model has them, its tie-break
rules.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
MANIFEST = REPO / "fleet" / "pretrained" / "manifest.json"
BEGIN = "<!-- headline:begin -->"
END = "<!-- headline:end -->"


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.1f} %"


def _ratio(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}×"


def _short(commit: str) -> str:
    return commit[:7] if commit != "unknown" else commit


def _both(trained: str, evaluated: str) -> str:
    """One cell for what training and evaluation ran on: once when they are the same."""
    return trained if trained == evaluated else f"{trained} (eval: {evaluated})"


def render(manifest: dict[str, Any]) -> str:
    """The headline table (markdown) and one line saying where its numbers come from: one row
    per evaluated policy, the models by fleet size."""
    lines = [
        "| scenario | policy | reached / inspected | crashed | battery | length× | turns× "
        "| trained (s) | commit | machine |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    plants = []
    models = sorted(manifest["models"].items(), key=lambda item: (item[1]["n_agents"], item[0]))
    for name, model in models:
        ev = model["evaluation"]
        shared = model["targets_mode"] == "shared"
        key, word = ("inspected_rate", "inspected") if shared else ("reached_rate", "reached")
        commit = _both(f"`{_short(model['trained_commit'])}`", f"`{_short(ev['commit'])}`")
        machine = _both(model["trained_machine"], ev["machine"])
        plants.append(f"{name} {ev['episodes']}")
        for row in ev["rows"]:
            rates = row["rates"]
            lines.append(
                f"| `{name}` | {row['policy']} | {_pct(rates[key])} {word} "
                f"| {_pct(rates['crashed_rate'])} | {_pct(rates['battery_rate'])} "
                f"| {_ratio(row['length_ratio'])} | {_ratio(row['turns_ratio'])} "
                f"| {model['wall_seconds']:.0f} | {commit} | {machine} |"
            )
    lines += [
        "",
        "Each row: `fleet eval pretrained:NAME` on unseen evaluation plants of the model's seed "
        f"({', '.join(plants)} plants); rates per UAV flight (reached) or of the points "
        "(inspected), length and turns of the first leg against the oracle's.",
    ]
    return "\n".join(lines)


def block(text: str) -> str | None:
    """What ``text`` holds between the headline markers (None without them)."""
    if BEGIN not in text or END not in text:
        return None
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def replace(text: str, table: str) -> str:
    """``text`` with ``table`` between the headline markers."""
    head, rest = text.split(BEGIN, 1)
    return f"{head}{BEGIN}\n{table}\n{END}{rest.split(END, 1)[1]}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="replace README.md's headline table")
    mode.add_argument("--check", action="store_true", help="exit 1 when README.md's is stale")
    p.add_argument("--manifest", type=Path, default=MANIFEST)
    p.add_argument("--readme", type=Path, default=README)
    args = p.parse_args(argv)
    table = render(json.loads(args.manifest.read_text()))
    if not (args.write or args.check):
        print(table)
        return 0
    text = args.readme.read_text()
    if block(text) is None:
        print(f"headline: {args.readme} has no {BEGIN} ... {END} block", file=sys.stderr)
        return 1 if args.check else 2
    if args.check:
        if block(text) != table:
            print(f"headline: {args.readme}'s table is stale: run scripts/headline.py --write")
            return 1
        return 0
    args.readme.write_text(replace(text, table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
