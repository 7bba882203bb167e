"""The damaged-file matrix (tests/damage_matrix.py): every file `check`, `validate`, `estimate` and `train`
read, each damage (missing, empty, truncated, garbage bytes, wrong size or dtype, NaN/inf, K of the wrong
length, depth_scale <= 0, ids that do not match, ...), through each command that reads it; a case is
handled on exit 2 with the file named, no traceback and nothing written.

    .venv/bin/python bench/bench_damaged_files.py [--commands check validate ...] [--kinds "rgb PNG" ...]

Prints one row per file and damage, one column per command (ok, NO or -), then every case not handled
with what went wrong, and the totals. About 15 min on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from damage_matrix import READS, cases, make_fixture, run_case


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commands", nargs="+", default=list(READS))
    ap.add_argument("--kinds", nargs="+", default=None)
    a = ap.parse_args()
    todo = [c for c in cases() if c[0] in a.commands and (a.kinds is None or c[1] in a.kinds)]
    with tempfile.TemporaryDirectory() as tmp:
        fixture = make_fixture(Path(tmp) / "fixture")
        results = {}
        for i, (cmd, kind, dmg) in enumerate(todo):
            results[cmd, kind, dmg] = run_case(fixture, Path(tmp) / "case", cmd, kind, dmg)
            print(f"\r{i + 1}/{len(todo)} cases", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    cmds = [c for c in READS if c in a.commands]
    rows = list(dict.fromkeys((k, d) for _, k, d in sorted(todo, key=lambda c: [k for _, k, _ in todo].index(c[1]))))
    print(f"{'file':<26}{'damage':<30}" + "".join(f"{c:>10}" for c in cmds))
    for kind, dmg in rows:
        cells = ["-" if (c, kind, dmg) not in results else ("ok" if results[c, kind, dmg].handled else "NO")
                 for c in cmds]
        print(f"{kind:<26}{dmg:<30}" + "".join(f"{x:>10}" for x in cells))
    bad = [o for o in results.values() if not o.handled]
    print(f"\n{len(results) - len(bad)} of {len(results)} cases handled")
    for o in bad:
        print(f"  {o.command} / {o.kind} / {o.damage}: {o.why}")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
