"""Fuzz dashvo's readers: coverage-guided with atheris, or random mutation without it.

    python bench/fuzz.py gpmf --seconds 1800          # one target, 30 min
    python bench/fuzz.py all --seconds 15             # every target, 15 s each (CI)

A target gets bytes and must return or raise a DashvoError; any other exception is a crash:
the input is saved under --crashes (default fuzz-crashes/) and the run exits 1. The figures
(executions, seconds, coverage where atheris gives it) are printed at the end of each target.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fuzz"))

from seeds import seeds  # noqa: E402
from targets import TARGETS  # noqa: E402


def mutate(data: bytes, rng: random.Random, pool: list[bytes]) -> bytes:
    """One random edit: flip, insert, delete, duplicate, splice or an interesting number."""
    b = bytearray(data or b"\0")
    for _ in range(rng.randint(1, 8)):
        op = rng.randrange(7)
        i = rng.randrange(len(b)) if b else 0
        if op == 0 and b:
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 2 and len(b) > 1:
            del b[i:i + rng.randint(1, 16)]
        elif op == 3 and b:
            j = rng.randrange(len(b))
            b[i:i] = b[j:j + rng.randint(1, 64)]
        elif op == 4 and pool:
            other = rng.choice(pool)
            j = rng.randrange(len(other) or 1)
            b = b[:i] + bytearray(other[j:j + rng.randint(1, 256)])
        elif op == 5:
            word = rng.choice([b"nan", b"inf", b"-inf", b"1e308", b"-1", b"0", b"1e-320",
                               b"\xff\xff\xff\xff", b"\x7f\xff\xff\xff", b"\0\0\0\0"])
            b[i:i + rng.randint(0, 4)] = word
        elif b:
            b[i] = rng.choice([0, 1, 0x7F, 0x80, 0xFF, ord("\n"), ord(","), ord(" ")])
    return bytes(b)


def random_run(name: str, seconds: float, seed: int, crashes: Path) -> int:
    """Random mutation of the seeds for `seconds`; returns the number of crashes found."""
    target, pool = TARGETS[name], seeds(name) or [b""]
    rng = random.Random(seed)
    end, n, found = time.monotonic() + seconds, 0, 0
    while time.monotonic() < end:
        data = mutate(rng.choice(pool), rng, pool)
        n += 1
        try:
            target(data)
        except Exception as exc:  # noqa: BLE001 - a crash is what we look for
            found += 1
            path = save(crashes, name, data)
            print(f"{name}: crash {type(exc).__name__}: {exc} -> {path}", file=sys.stderr)
    print(f"{name}: {n} executions in {seconds:g} s (random mutation, seed {seed}), "
          f"{found} crash(es)")
    return found


def save(crashes: Path, name: str, data: bytes) -> Path:
    import hashlib

    crashes.mkdir(parents=True, exist_ok=True)
    path = crashes / f"{name}-{hashlib.sha1(data).hexdigest()[:12]}"
    path.write_bytes(data)
    return path


def atheris_run(name: str, seconds: float, crashes: Path, extra: list[str]) -> int:
    """One atheris process per target (atheris.Fuzz() never returns); its exit code."""
    import tempfile

    crashes.mkdir(parents=True, exist_ok=True)
    log = crashes / f"{name}.log"
    # the corpus (seeds and what libFuzzer adds) is the run's own: removed after it
    with tempfile.TemporaryDirectory(prefix=f"dashvo-fuzz-{name}-") as folder:
        corpus = Path(folder)
        for i, s in enumerate(seeds(name)):
            (corpus / f"seed{i}").write_bytes(s)
        cmd = [sys.executable, __file__, name, "--child", f"-max_total_time={int(seconds)}",
               "-max_len=65536", "-rss_limit_mb=4096", "-timeout=20", "-print_final_stats=1",
               f"-artifact_prefix={crashes}/{name}-", *extra, str(corpus)]
        with log.open("w") as f:
            rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
    text = log.read_text(errors="replace")
    runs = re.findall(r"stat::number_of_executed_units:\s*(\d+)", text)
    cov = re.findall(r"cov: (\d+) ft: (\d+)", text)
    print(f"{name}: {runs[-1] if runs else '?'} executions in {seconds:g} s (atheris)"
          + (f", coverage {cov[-1][0]} edges / {cov[-1][1]} features" if cov else "")
          + (", no crash" if rc == 0 else f", FAILED (exit {rc}); log {log}"), flush=True)
    if rc != 0:
        print("\n".join(text.splitlines()[-40:]), file=sys.stderr)
    return rc


def child(name: str, argv: list[str]) -> None:
    import atheris

    with atheris.instrument_imports(include=["dashvo"]):
        import dashvo.camera.io  # noqa: F401
        import dashvo.telemetry.gpx  # noqa: F401
        import dashvo.telemetry.report  # noqa: F401
        import dashvo.telemetry.settings  # noqa: F401
        import dashvo.telemetry.source  # noqa: F401
        import dashvo.trajectory.readers  # noqa: F401
    atheris.Setup([sys.argv[0], *argv], TARGETS[name])
    atheris.Fuzz()


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[2] == "--child":
        child(sys.argv[1], sys.argv[3:])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target", choices=[*TARGETS, "all"])
    ap.add_argument("--seconds", type=float, default=60.0, help="per target (default 60)")
    ap.add_argument("--crashes", type=Path, default=Path("fuzz-crashes"),
                    help="folder for crashing inputs (default ./fuzz-crashes)")
    ap.add_argument("--random", action="store_true",
                    help="random mutation even when atheris is installed")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random mutation")
    ap.add_argument("libfuzzer", nargs="*", help="extra libFuzzer flags (atheris only)")
    args = ap.parse_args()
    names = list(TARGETS) if args.target == "all" else [args.target]
    try:
        import atheris  # noqa: F401
        have_atheris = not args.random
    except ImportError:
        have_atheris = False
        print("atheris is not installed: random mutation instead", file=sys.stderr)
    os.environ.setdefault("MPLBACKEND", "Agg")
    failed = 0
    for name in names:
        if have_atheris:
            failed += atheris_run(name, args.seconds, args.crashes, args.libfuzzer) != 0
        else:
            failed += random_run(name, args.seconds, args.seed, args.crashes) > 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
