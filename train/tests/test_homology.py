"""Betti numbers as the LCX server computes them (lcx_proto::homology, through
the lcx_env bindings) against gudhi's persistent homology over Z/2, on random
complexes and on the complexes of real `lcx up` runs (train/tests/data/complexes,
made by scripts/homology_fixtures.py; each also records the server's own b0/b1
at the end of that run). Only the comparisons with gudhi need gudhi (the `gudhi`
fixture: a skip without it, a failure under CI=true); the rest always run."""

import gzip
import itertools
import json
import pathlib

import numpy as np
import pytest

import lcx_env

DATA = pathlib.Path(__file__).parent / "data" / "complexes"


@pytest.fixture
def gudhi():
    return pytest.importorskip("gudhi", reason="gudhi is not installed (scripts/test-python.sh installs it)")


def gudhi_betti(gudhi, simplices):
    """b0, b1, b2 and the Euler characteristic of the 2-skeleton, by gudhi."""
    tree = gudhi.SimplexTree()
    for s in simplices:
        tree.insert(list(s))
    tree.compute_persistence(homology_coeff_field=2, persistence_dim_max=True)
    betti = list(tree.betti_numbers()) + [0, 0, 0]
    counts = [0, 0, 0]
    for s, _ in tree.get_simplices():
        counts[len(s) - 1] += 1
    return {"b0": betti[0], "b1": betti[1], "b2": betti[2], "euler_characteristic": counts[0] - counts[1] + counts[2]}


def closure(views):
    """Every face up to dimension 2 of every view (as the complex stores them)."""
    out = set()
    for v in views:
        ids = sorted(set(v))
        for k in (1, 2, 3):
            out.update(itertools.combinations(ids, k))
    return [list(s) for s in out]


@pytest.mark.parametrize("seed", range(12))
def test_random_complexes_agree_with_gudhi(seed, gudhi):
    rng = np.random.default_rng(seed)
    ids = int(rng.integers(6, 40))
    views = [rng.choice(ids, size=int(rng.integers(1, 6)), replace=False).tolist() for _ in range(int(rng.integers(5, 60)))]
    simplices = closure(views)
    assert lcx_env.betti(simplices) == gudhi_betti(gudhi, simplices)


def test_a_ring_has_one_hole_and_chords_split_it():
    ring = [[i, (i + 1) % 6] for i in range(6)]
    assert lcx_env.betti(closure(ring)) == {"b0": 1, "b1": 1, "b2": 0, "euler_characteristic": 0}
    # a triangle on three chords: the hexagon becomes three quadrilateral holes round a filled triangle
    # (6 vertices, 9 edges, 1 triangle: one piece, 6 - 9 + 1 = -2 = 1 - 3 + 0)
    chords = closure(ring + [[0, 2, 4]])
    assert lcx_env.betti(chords) == {"b0": 1, "b1": 3, "b2": 0, "euler_characteristic": -2}


def test_the_ring_with_chords_agrees_with_gudhi(gudhi):
    chords = closure([[i, (i + 1) % 6] for i in range(6)] + [[0, 2, 4]])
    assert lcx_env.betti(chords) == gudhi_betti(gudhi, chords)


def test_a_set_not_closed_under_faces_is_refused():
    with pytest.raises(ValueError, match="not closed under faces"):
        lcx_env.betti([[1], [2], [3], [1, 2], [1, 2, 3]])
    with pytest.raises(ValueError, match="listed twice"):
        lcx_env.betti([[1], [1]])
    with pytest.raises(ValueError):
        lcx_env.betti([[1, 1]])


def fixtures():
    return sorted(DATA.glob("*.json.gz"))


def test_there_are_complexes_from_real_runs():
    assert len(fixtures()) >= 3, f"expected fixtures in {DATA}"


def real_run(path):
    with gzip.open(path, "rt") as f:
        run = json.load(f)
    assert len(run["simplices"]) > 1000, "a real run's complex"
    return run


@pytest.mark.parametrize("path", fixtures(), ids=lambda p: p.name)
def test_complexes_of_real_runs_have_the_servers_betti_numbers(path):
    run = real_run(path)
    ours = lcx_env.betti(run["simplices"])
    assert [ours["b0"], ours["b1"]] == run["server_betti"], "the server's numbers at the end of the run"


@pytest.mark.parametrize("path", fixtures(), ids=lambda p: p.name)
def test_complexes_of_real_runs_agree_with_gudhi(path, gudhi):
    simplices = real_run(path)["simplices"]
    assert lcx_env.betti(simplices) == gudhi_betti(gudhi, simplices)
