"""The demo's figures in the README and in docs/getting-started.md, from a run of the demo.

    python docs/figures.py            # runs the README's demo command, rewrites both blocks
                                      # and the pictures docs/rocky_{start,contact,end}.png
    python docs/figures.py --check    # runs it and says whether the blocks still hold

The README's first command installs planetsim and runs the demo; this runs its
``planetsim run`` part exactly (into a temporary folder, with an empty settling cache, as
on a fresh machine), and writes what it made, the steps, the simulated time, the
recording's size and the wall time, between the ``demo`` markers of both files, and the
native viewer's window (headless) at the start, at contact and at the end. The tests
run the same demo and check the figures against it (tests/test_readme.py).
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = (README, ROOT / "docs" / "getting-started.md")
BLOCK = re.compile(r"(<!-- demo:start -->\n)(.*?)(<!-- demo:end -->)", re.DOTALL)
MIB = 1024 * 1024

sys.path.insert(0, str(ROOT))  # the checkout's planetsim, when run as python docs/figures.py
from sim.scene import load_scene
from sim.units import Units


def commands(readme: Path = README) -> tuple[str, str]:
    """The README's two commands: its first two bash blocks (the demo, the tests)."""
    blocks = re.findall(r"```bash\n(.*?)\n```", readme.read_text(), re.DOTALL)
    if len(blocks) < 2:
        raise ValueError(f"{readme}: fewer than two bash blocks (the demo's command and the tests')")
    return blocks[0].strip(), blocks[1].strip()


def demo_arguments(readme: Path = README) -> list[str]:
    """The arguments of the demo command's ``planetsim run`` (after ``planetsim``)."""
    demo = commands(readme)[0]
    for part in demo.split("&&"):
        words = shlex.split(part)
        if words and words[0].endswith("planetsim") and words[1:2] == ["run"]:
            return words[1:]
    raise ValueError(f"{readme}: the demo command runs no `planetsim run`: {demo}")


@dataclass(frozen=True)
class Demo:
    steps: int
    t_end: float  # [time], the scene's code unit
    hours: float  # simulated
    recording_mib: float
    wall_s: float


def run_demo(out: Path, readme: Path = README) -> Demo:
    """The demo as the README runs it, into ``out`` (its ``--out`` replaced), with an empty
    settling cache of its own, and what it made."""
    arguments = demo_arguments(readme)
    if "--out" in arguments:
        index = arguments.index("--out")
        arguments[index + 1] = str(out)
    else:
        arguments += ["--out", str(out)]
    with tempfile.TemporaryDirectory() as cache:
        started = time.perf_counter()
        result = subprocess.run(
            [sys.executable, "-m", "sim", *arguments, "--quiet"],
            cwd=ROOT,
            env={**os.environ, "PLANETSIM_CACHE": cache},
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f"the demo failed (exit {result.returncode}): {result.stderr.strip()[-400:]}")
    with open(out / "statistics.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    time_s = Units.from_scene(load_scene(ROOT / arguments[1]).units).time_s
    return Demo(
        steps=int(last["step"]),
        t_end=float(last["time"]),
        hours=float(last["time"]) * time_s / 3600.0,
        recording_mib=(out / "recording.rrd").stat().st_size / MIB,
        wall_s=wall,
    )


def block(demo: Demo) -> str:
    return (
        f"On 2 cores the run takes about {demo.wall_s / 60:.0f} minutes, settling the two bodies\n"
        f"included; it makes {demo.steps} steps to t = {demo.t_end:g} ({demo.hours:.1f} h of simulated time)\n"
        f"and writes `out/rocky/recording.rrd` ({demo.recording_mib:.0f} MiB), with a snapshot and the\n"
        "statistics beside it (these figures: `python docs/figures.py`, from a run of the command above).\n"
    )


def stated(page: Path) -> dict[str, float]:
    """The figures a page's demo block states: steps, t_end, recording_mib."""
    match = BLOCK.search(page.read_text())
    if match is None:
        raise ValueError(f"{page}: no demo block (<!-- demo:start --> ... <!-- demo:end -->)")
    text = match.group(2)
    figures = re.search(r"makes (\d+) steps to t = ([\d.]+) .*?\((\d+) MiB\)", text, re.DOTALL)
    if figures is None:
        raise ValueError(f"{page}: the demo block does not state its steps, end time and size: {text!r}")
    return {"steps": int(figures[1]), "t_end": float(figures[2]), "recording_mib": float(figures[3])}


def pictures(out: Path) -> None:
    """docs/rocky_start.png, rocky_contact.png and rocky_end.png: the viewer's window at the
    first step, the first at or after contact and the last."""
    from viewer.screenshots import screenshots

    with open(out / "statistics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    contact_time = load_scene(ROOT / demo_arguments()[1]).initial_conditions.time_to_contact
    contact = next(int(r["step"]) for r in rows if float(r["time"]) >= contact_time)
    steps = {"start": 0, "contact": contact, "end": int(rows[-1]["step"])}
    shots = screenshots(out / "recording.rrd", list(steps.values()), out / "shots")
    for name, step in steps.items():
        target = ROOT / "docs" / f"rocky_{name}.png"
        target.write_bytes(shots["window", step].read_bytes())
        print(f"wrote {target.relative_to(ROOT)} (step {step})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not rewrite")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        demo = run_demo(Path(scratch) / "rocky")
        if not args.check:
            pictures(Path(scratch) / "rocky")
    print(f"the demo: {demo}")
    stale = []
    for page in PAGES:
        text = page.read_text()
        new = BLOCK.sub(lambda m: m.group(1) + block(demo) + m.group(3), text)
        if args.check:
            figures = stated(page)
            if figures["steps"] != demo.steps or abs(figures["recording_mib"] - demo.recording_mib) > 1:
                stale.append(page)
        elif new != text:
            page.write_text(new)
            print(f"rewrote {page.relative_to(ROOT)}")
    if stale:
        print(f"stale: {', '.join(str(p.relative_to(ROOT)) for p in stale)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
