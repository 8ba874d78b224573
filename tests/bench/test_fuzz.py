"""The fuzz contract, bounded: every target of bench/fuzz.py for a fixed number of derandomized
hypothesis cases (a few seconds each), plus a few cases through a real `pcvr build` process.

A defect here is a traceback, a hang, a wrong exit status, a refusal that is not one line naming
the file, a built dataset that fails --check, or files left behind; `pcvr bench fuzz --minutes N`
runs the same targets for longer.
"""

from __future__ import annotations

import pytest

from bench import fuzz

EXAMPLES = {"las": 100, "las14": 60, "laz": 50, "ply": 80, "ply-ascii": 60, "text": 120, "dataset": 120, "e57": 30}


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    from services.loader.build import kernels

    kernels.warm_up()  # compiled before the first case's time bound starts
    root = tmp_path_factory.mktemp("seeds")
    out = {}
    for name, target in fuzz.TARGETS.items():
        (root / name).mkdir()
        out[name] = target.seed(root / name)
    return out


@pytest.mark.parametrize("name", sorted(fuzz.TARGETS))
def test_fuzzed_inputs_are_built_or_refused_in_one_sentence(name, seeds, tmp_path):
    target, tally = fuzz.TARGETS[name], fuzz.Tally()
    fuzz.explore(target, seeds[name], tmp_path, tally, examples=EXAMPLES[name], derandomize=True)
    assert not tally.defects, "\n".join(f"{m}\n  {case}" for m, case in tally.defects.values())
    assert tally.tried >= EXAMPLES[name] // 2
    assert sum(tally.outcomes.values()) > 0  # cases ran to an outcome, not only to known defects


def test_a_defect_is_caught_with_its_case(tmp_path):
    """The harness itself: a check that breaks the contract is recorded with its case."""
    from hypothesis import strategies as st

    def check(_seed, n, _work):
        if n > 3:
            raise fuzz.Defect("traceback", "boom", "x.py:1")
        return "built"

    target = fuzz.Target("probe", lambda d: None, lambda _s: st.integers(0, 100), check)
    tally = fuzz.Tally()
    fuzz.explore(target, None, tmp_path, tally, examples=50, derandomize=True)
    assert list(tally.defects) == ["traceback x.py:1"]
    assert "case=" in next(iter(tally.defects.values()))[1]


def test_a_refusal_in_one_sentence_passes_the_harness(tmp_path):
    rc, _, err = fuzz.pcvr(["info", "--check", str(tmp_path)], timeout_s=30)  # no meta.json
    assert rc == 2
    fuzz.one_sentence(err, tmp_path.name, "pcvr info")
    with pytest.raises(fuzz.Defect, match="does not name"):
        fuzz.one_sentence(err, "elsewhere.las", "pcvr info")


def test_the_child_process_turns_a_crash_and_a_hang_into_defects_and_starts_again():
    """E57 cases run in bench.isolated's child: pye57 is C++, and a signal there must end only
    the child, recorded as a defect naming it; a case that never returns is killed."""
    from bench.isolated import Child

    child = Child(warm=False)
    try:
        with pytest.raises(fuzz.Defect, match="SIGABRT") as crash:
            child.call("os", "abort", (), timeout_s=30)
        assert crash.value.kind == "crash"
        with pytest.raises(fuzz.Defect, match="did not return within 0.5 s") as hang:
            child.call("time", "sleep", (60,), timeout_s=0.5)
        assert hang.value.kind == "hang"
        assert child.call("os.path", "basename", ("/x/in.e57",), timeout_s=30) == "in.e57"
        assert child.started == 3  # a fresh child after each
    finally:
        child.close()


def test_an_e57_mutation_keeps_its_pages_checksums_good_unless_it_is_raw(seeds):
    from bench import e57_mutations as E

    data = seeds["e57"]
    assert all(
        E.crc32c(data[i : i + E.PAYLOAD]) == int.from_bytes(data[i + E.PAYLOAD : i + E.PAGE], "big")
        for i in range(0, len(data), E.PAGE)
    )  # the seed's own, as libE57 wrote them
    for ops in ([("xml", ("value", 7, "-1"))], [("section", (1, "packet_streams", 0))], [("header", ("minor", 9))]):
        m = E.mutate(data, ops, fuzz.apply_bytes)
        assert m != data and E.paged(E.logical(m)) == m and len(m) == E.header(m)["file_length"]
    raw = E.mutate(data, [("raw", [("flip", 2000, 3)])], fuzz.apply_bytes)
    assert E.paged(E.logical(raw)) != raw


@pytest.mark.parametrize("case", ["header", "body"])
def test_a_damaged_las_through_a_real_process(case, seeds, tmp_path):
    """In a child process a crash (a signal) or a hang would show as it does to a user."""
    data = bytearray(seeds["las"])
    if case == "header":
        data[104] = 77  # point format 77
    else:
        data = data[: len(data) - 1000]
    inp = tmp_path / "in.las"
    inp.write_bytes(bytes(data))
    rc, err = fuzz.subprocess_case(inp, tmp_path / "out.pcvr")
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "in.las" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.las"]
