"""Random FMI call sequences (tests/c/fuzz.c) against the sanitizer builds of the four FMUs
in one process: seeded, reproducible, bounded work per sequence.  A failure prints the
sequence's calls and the command that replays it."""
from __future__ import annotations

import re

import pytest

from fmu_harness import build_driver, run_driver, sanitizer_binaries, sanitizer_clean

SEED = 20240609
SEQUENCES = 3000


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    exe, bins = build_driver("fuzz", d), sanitizer_binaries(d)
    libs = [str(p) for m in ("NCPG", "Pike", "Servo", "Imu") for p in (bins[m].lib, bins[m].meta)]
    return lambda *args, **env: run_driver(exe, libs + [str(a) for a in args], timeout=600, **env)


def test_random_call_sequences_break_nothing(fuzz):
    r = fuzz(SEED, SEQUENCES)
    assert r.returncode == 0 and sanitizer_clean(r), r.stdout + r.stderr[-6000:]
    m = re.search(r"fuzz OK: seed (\d+), (\d+) sequences, (\d+) calls", r.stdout)
    assert m and int(m.group(2)) == SEQUENCES and int(m.group(3)) > 20 * SEQUENCES, r.stdout
    resealed = re.search(r"behind a valid checksum: (\d+) accepted, (\d+) refused", r.stdout)
    assert resealed and int(resealed.group(2)) > 0, r.stdout   # the content checks ran, not only the checksum


def test_a_sequence_replays_alone(fuzz):
    """Sequence k of a seed makes the same calls whether run alone (the replay command a
    failure prints) or after the others: a digest of its calls is the same."""
    together = fuzz(SEED, 10, FUZZ_DIGESTS="1")
    alone = fuzz(SEED, 10, 7)
    assert together.returncode == 0 and alone.returncode == 0, together.stderr[-3000:] + alone.stderr[-3000:]
    digests = dict(re.findall(r"sequence (\d+) digest (\w+)", together.stdout))
    assert len(digests) == 10 and len(set(digests.values())) == 10
    assert re.findall(r"sequence (\d+) digest (\w+)", alone.stdout) == [("7", digests["7"])]
