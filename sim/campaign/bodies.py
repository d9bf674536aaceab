"""The bodies of a point's scene, prepared once per distinct pair before its runs:
``python -m sim.campaign.bodies SCENE --set KEY=VALUE ... --json OUT`` builds the target and
the impactor (settling each where the scene asks for it, which fills the settling cache
that every run of the pair then reads) and writes their masses, radii and particle counts
[code units] to OUT.  It is a child process of a worker, as the runs are: settling starts
the compute backend, which a worker's own process should not hold."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def body_summary(scene) -> dict:
    """{role: {mass, radius, particles}} of a ``planets`` scene's bodies, built (and
    settled, through the cache) as the run will build them."""
    from ..problems.planets import build_bodies

    ic = scene.initial_conditions
    bodies, _ = build_bodies(scene, ic, np.random.default_rng(scene.scene.seed))
    return {
        role: {"mass": float(body.mass.sum()), "radius": float(radius), "particles": int(body.n)}
        for role, (body, radius) in bodies.items()
    }


def main(argv: list[str] | None = None) -> int:
    from ..scene import load_scene
    from ..vocabulary import SceneError

    parser = argparse.ArgumentParser(prog="python -m sim.campaign.bodies")
    parser.add_argument("scene")
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--json", required=True)
    args = parser.parse_args(argv)
    try:
        scene = load_scene(args.scene, args.set)
        summary = body_summary(scene)
    except (SceneError, RuntimeError, ValueError) as error:
        print(f"planetsim: error: {str(error).splitlines()[0]}", file=sys.stderr)
        return 2
    from ..files import write_text

    write_text(args.json, json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
