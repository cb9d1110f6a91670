"""A robustness check: random valid combinations of every switch run without a traceback.

Every key of ``config.SCHEMA`` with a fixed set of values (a choice or a boolean, except the
output and failure-handling switches, which select no model code) is drawn at random, seeded, on
the tests' sail for combinations (``tests/sails.py``: 3 tethers x 2 elements of 500 m, a 2-element
aux ring, every gain on, a reel-out of 300 -> 500 m, 0.1 s). Each draw is run by ``es.simulate``; a ConfigError is a refusal (fine), any
other exception a failure. Prints one JSON line per draw and exits 1 if any draw raised.

    python benchmarks/fuzz_configs.py --seed 7 --draws 30
"""

import argparse
import json
import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

import esail_jax as es
from esail_jax.config import ConfigError, iter_keys

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from sails import TINY_COMBINATIONS  # noqa: E402  (the tests' sail for every combination)

SKIP = {"output.progress", "solver.on_failure"}
"""Switches that select no model code."""

def switches():
    """Dotted key -> its values, for every choice and boolean key of the schema but :data:`SKIP`."""
    out = {}
    for dotted, key in iter_keys():
        if dotted in SKIP:
            continue
        if key.choices is not None:
            out[dotted] = list(key.choices)
        elif key.kind is bool:
            out[dotted] = [False, True]
    return out


def config(case, wind_file):
    """The Config of one case (dotted key -> value) on the tiny sail; raises ConfigError if refused."""
    extra = {"environment.wind_file": wind_file} if case.get("environment.wind_model") == "series" else {}
    return es.default_config().replace(**{**TINY_COMBINATIONS, **case, **extra})


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--draws", type=int, default=24)
    args = ap.parse_args()
    wind = Path(tempfile.mkdtemp()) / "wind.csv"
    wind.write_text("time [h],speed [km/s],density [cm^-3],temperature [K]\n0,400,7.3,139254\n1,450,5.0,150000\n")
    rng, options, failed = random.Random(args.seed), switches(), 0
    for i in range(args.draws):
        t0 = time.perf_counter()
        case = {k: rng.choice(v) for k, v in options.items()}
        try:
            cfg = config(case, str(wind))
        except ConfigError as err:
            status, message = "refused", str(err)
        else:
            try:
                ds = es.simulate(cfg)
                status, message = ds.attrs["status"], ds.attrs["message"]
            except Exception:  # noqa: BLE001 - the point is to catch everything
                status, message, failed = "TRACEBACK", traceback.format_exc()[-2000:], failed + 1
        print(json.dumps({"draw": i, "status": status, "seconds": round(time.perf_counter() - t0, 1),
                          "case": case, "message": message}), flush=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
