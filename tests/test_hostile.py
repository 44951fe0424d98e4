"""A hostile user's cases, one row each: the command exits 2 with one line on stderr that
names the cause, before any work (less than a second of compilation, no program of ours),
and no file under the test's folder changes. Each row builds its folder, then runs the
command in this process (``ehaarm._cli._main.main``). Library-level members of the same
classes follow the table."""

import fnmatch
import hashlib
import json
import shutil
import zipfile

import jax
import numpy as np
import pytest

import ehaarm as ea
import ehaarm.sweep as sw
from ehaarm._cli._main import main
from ehaarm._control._gains import bench_gains_path
from ehaarm._io import shipped_weights_path
from ehaarm._studies._robustness._degradation import radius_folder
from ehaarm._studies._robustness._store import SWEEP_FILES, _read_chunk, settings_digest

SMALL = dict(scenario="sim-uncertain", controllers=("pid",), samples=4, t1=0.5, block=2, chunk=2)
SWEEP = ["sweep", "--scenario", "sim-uncertain", "--controller", "pid", "--samples", "4"]
SWEEP += ["--t1", "0.5", "--block", "2", "--chunk", "2", "--no-progress", "--cpu-workers", "0"]
TUNE = ["tune", "--scenario", "sim-pid", "--controller", "pid", "--batch", "2", "--steps", "1"]
TUNE += ["--heldout", "0", "--cpu-workers", "0", "--out", "g.json"]
REPLAY = ["simulate", "--from-sweep", "r", "--sample", "1", "--out", "x.npz"]


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished small sweep (test_reliability's settings, so one program for both)."""
    out = tmp_path_factory.mktemp("hostile") / "done"
    sw.run_sweep(sw.SweepConfig(**SMALL), out, progress=False, log=lambda m: None)
    return out


# ----------------------------------------------------------------------------- folder makers
def _foreign(name, text="notes\n"):
    def make(tmp, done):
        (tmp / "d").mkdir()
        (tmp / "d" / name).write_text(text)

    return make


def _copy(edit):
    def make(tmp, done):
        shutil.copytree(done, tmp / "r")
        edit(tmp / "r")

    return make


def _settings(text):
    return _copy(lambda r: (r / "sweep.json").write_text(text))


def _schema(version):
    def edit(r):
        doc = json.loads((r / "sweep.json").read_text())
        (r / "sweep.json").write_text(json.dumps({**doc, "schema_version": version}))

    return _copy(edit)


def _edited(**changes):
    """The finished sweep with its recorded settings edited by hand (``changes``)."""

    def edit(r):
        doc = json.loads((r / "sweep.json").read_text())
        doc["settings"].update(changes)
        (r / "sweep.json").write_text(json.dumps(doc))

    return _copy(edit)


def _swap_chunks(r):
    a, b = r / "chunks" / "pid_000000.npz", r / "chunks" / "pid_000001.npz"
    a.rename(r / "chunks" / "x")
    b.rename(a)
    (r / "chunks" / "x").rename(b)


def _huge_npy(path, member="weights_1"):
    """An .npz whose member ``member`` declares shape (10^15,) and holds no data."""
    with zipfile.ZipFile(path, "w") as z, z.open(f"{member}.npy", "w") as f:
        np.lib.format.write_array_header_1_0(
            f, {"descr": "<f8", "fortran_order": False, "shape": (10**15,)}
        )


def _w0(kind):
    def make(tmp, done):
        if kind == "huge":
            _huge_npy(tmp / "w.npz")
        elif kind == "empty":  # a network of 0 nodes
            arrays = dict(np.load(shipped_weights_path()))
            for k in ("centres_1", "sigma2_1", "weights_1"):
                arrays[k] = arrays[k][:0]
            np.savez(tmp / "w.npz", **arrays)

    return make


def _nothing(tmp, done):
    pass


def _file(name, text):
    def make(tmp, done):
        (tmp / name).write_text(text)

    return make


def _input_in(folder, name, source):
    """A copy of an input file (``source``: "gains" or "w0") at ``folder/name``."""
    src = bench_gains_path("tbc") if source == "gains" else shipped_weights_path()

    def make(tmp, done):
        (tmp / folder).mkdir(parents=True)
        shutil.copyfile(src, tmp / folder / name)

    return make


def _earlier_reproduction(tmp, done):
    """A folder an earlier reproduction wrote (its report), and a gains file that is no JSON."""
    ea.OutputFolder(tmp / "d", "reproduce", ["REPORT.md"]).record()
    (tmp / "d" / "REPORT.md").write_text("an earlier report\n")
    (tmp / "g.json").write_text("not json\n")


def _reproduced_sweep(tmp, done):  # a sweep's folder, given to another command
    shutil.copytree(done, tmp / "r")


DEEP = "[" * 100_000 + "]" * 100_000

# (case, folder maker, argv, what the line must say)
CASES = [
    ("F1 sweep into a folder of the user's", _foreign("summary.txt"), [*SWEEP, "--out", "d"], "did not write"),
    ("F1 reproduce into a folder of the user's", _foreign("REPORT.md"), ["reproduce", "--quick", "--out", "d"], "did not write"),
    ("F1 readings into a folder of the user's", _foreign("READINGS.md"), ["reproduce", "--readings", "--quick", "--out", "d"], "did not write"),
    ("F1 resume a folder of the user's", _foreign("notes.txt"), [*SWEEP, "--out", "d", "--resume"], "did not write"),
    ("F2 a bad gains file for a reproduction over an earlier one", _earlier_reproduction, ["reproduce", "--quick", "--out", "d", "--gains", "g.json"], "g.json"),
    ("G1 --gains paper beside a file named paper", _file("paper", '{"gains": {"C1": 2}}'), ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--t1", "0.2", "--gains", "paper", "--out", "x.npz"], "give it as ./paper"),
    ("G1 a sweep's --gains paper beside a file named paper", _file("paper", '{"gains": {"C1": 2}}'), [*SWEEP, "--gains", "paper", "--out", "s"], "give it as ./paper"),
    ("G2 a gain no controller has, with a note's worth of others", _file("g.json", '{"gains": {"C1": [1, 1], "kp": 1, "bogus": 3}}'), ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--t1", "0.2", "--gains", "g.json", "--out", "x.npz"], "unknown gain 'bogus' for the TBC"),
    ("G2 only another controller's gains", _file("g.json", '{"gains": {"kp": [1, 1], "ki": [1, 1]}}'), ["simulate", "--scenario", "sim-tbc", "--controller", "annc", "--t1", "0.2", "--gains", "g.json", "--out", "x.npz"], "is a gain of the ANNC"),
    ("G2 tune from only another controller's gains", _file("s.json", '{"gains": {"C1": [1, 1]}}'), [*TUNE, "--gains", "s.json"], "is a gain of the PID"),
    ("G2 a compared set of another controller's gains", _file("s.json", '{"gains": {"C1": [1, 1]}}'), [*TUNE[:-6], "--heldout", "2", "--cpu-workers", "0", "--out", "g.json", "--compare", "s.json"], "--compare s.json: none of the gains"),
    ("R2 a falsification's replay drawn over its figure", _file("falsify.png", "a figure"), ["simulate", "--from-falsify", "falsify.json", "--out", "x.npz", "--plot", "falsify.png"], "is a file of the falsification"),
    ("R3 a replay of a sweep whose chunks were swapped", _copy(_swap_chunks), [*REPLAY], "holds this sweep's pid chunk 1: it was renamed or moved"),
    ("R3 a replay of a sweep whose settings were edited", _edited(t1_s=0.4), [*REPLAY], "do not match their recorded digest"),
    ("R3 a replay of a sweep with a chunk missing", _copy(lambda r: (r / "chunks" / "pid_000001.npz").unlink()), [*REPLAY], "the sweep is unfinished; resume it"),
    ("R1 a sweep's replay with --leak-to", _reproduced_sweep, [*REPLAY, "--leak-to", "prior"], "--leak-to: a replay takes these"),
    ("R1 a falsification's replay with --save-dt", _nothing, ["simulate", "--from-falsify", "f.json", "--save-dt", "0.05", "--out", "x.npz"], "saves on the falsification's grid"),
    ("F1 reproduce into a sweep's folder", _reproduced_sweep, ["reproduce", "--quick", "--out", "r"], "outputs of ehaarm sweep"),
    ("F1 a degradation curve into a sweep's folder", _reproduced_sweep, [*SWEEP, "--radius", "0.1,0.3", "--vary", "m1", "--out", "r"], "outputs of ehaarm sweep"),
    ("H2 2e8 fixed steps", _nothing, ["sweep", "--scenario", "sim-tbc", "--controller", "tbc", "--samples", "2", "--t1", "0.2", "--dt", "1e-9", "--out", "hd"], "--dt"),
    ("H2 2e8 sample periods", _nothing, ["simulate", "--scenario", "bench-b", "--controller", "pid", "--t1", "0.2", "--sample-period", "1e-9", "--out", "x.npz"], "--sample-period"),
    ("T1 settings of the wrong shape", _settings('{"settings": 5}'), [*SWEEP, "--out", "r", "--resume"], "not a sweep's settings file"),
    ("T3 settings nested 1e5 deep, resumed", _settings(DEEP), [*SWEEP, "--out", "r", "--resume"], "nested too deeply"),
    ("T3 settings nested 1e5 deep, replayed", _settings(DEEP), ["simulate", "--from-sweep", "r", "--sample", "1", "--out", "x.npz"], "nested too deeply"),
    ("T3 settings with NaN", _settings('{"settings": {"a": NaN}, "settings_digest": "x"}'), [*SWEEP, "--out", "r", "--resume"], "NaN is not JSON"),
    ("W1 a sweep's gains file where it writes its summary", _input_in("o", "summary.json", "gains"), [*SWEEP, "--gains", "o/summary.json", "--out", "o", "--overwrite"], "destroy its own input"),
    ("W1 a sweep's W(0) where it writes its results", _input_in("o", "results_annc.npz", "w0"), [*SWEEP[:4], "annc", *SWEEP[5:], "--w0", "o/results_annc.npz", "--out", "o", "--overwrite"], "destroy its own input"),
    ("W1 a degradation curve's gains in a radius folder", _input_in("o/radius_0.1", "summary.json", "gains"), [*SWEEP, "--radius", "0.1", "--vary", "m1", "--gains", "o/radius_0.1/summary.json", "--out", "o", "--overwrite"], "destroy its own input"),
    ("W1 falsify's W(0) where it writes its result", _input_in("o", "falsify.json", "w0"), ["falsify", "--controller", "annc", "--w0", "o/falsify.json", "--out", "o", "--overwrite"], "destroy its own input"),
    ("W1 reproduce's gains where it writes its claims", _input_in("o", "claims.json", "gains"), ["reproduce", "--quick", "--gains", "o/claims.json", "--out", "o", "--overwrite"], "destroy its own input"),
    ("W2 a sweep into a folder under a file", _file("f", "x"), [*SWEEP, "--out", "f/s"], "'f' is a file"),
    ("W2 a search into a folder under a file", _file("f", "x"), ["falsify", "--controller", "tbc", "--out", "f/s"], "'f' is a file"),
    ("W2 a reproduction into a folder under a file", _file("f", "x"), ["reproduce", "--quick", "--out", "f/s"], "'f' is a file"),
    ("W2 the readings into a folder under a file", _file("f", "x"), ["reproduce", "--readings", "--quick", "--out", "f/s"], "'f' is a file"),
    ("W2 tuned gains into a folder under a file", _file("f", "x"), [*TUNE[:-1], "f/g.json"], "'f' is a file"),
    ("W2 a W(0) into a folder under a file", _file("f", "x"), ["pretrain", "--out", "f/w.npz"], "'f' is a file"),
    ("W2 a trajectory into a folder under a file", _file("f", "x"), ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--out", "f/x.npz"], "'f' is a file"),
    ("P1 a sweep's gains that break Definition 2", _file("g.json", '{"gains": {"rho0": 0.01}}'), [*SWEEP[:4], "tbc", *SWEEP[5:], "--gains", "g.json", "--out", "s"], "PPC needs"),
    ("P1 a sweep's envelope too narrow for the start", _file("g.json", '{"gains": {"rho0": 0.05}}'), [*SWEEP[:4], "tbc", *SWEEP[5:], "--gains", "g.json", "--out", "s"], "a wider envelope (rho0)"),
    ("P1 a search's envelope too narrow for the start", _file("g.json", '{"gains": {"rho0": 0.05}}'), ["falsify", "--controller", "tbc", "--gains", "g.json", "--out", "s"], "a wider envelope (rho0)"),
    ("P1 a curve's envelope too narrow for the start", _file("g.json", '{"gains": {"rho0": 0.05}}'), [*SWEEP[:4], "tbc", *SWEEP[5:], "--radius", "0.1", "--vary", "m1", "--gains", "g.json", "--out", "s"], "a wider envelope (rho0)"),
    ("T3 settings of an unknown version, resumed", _schema(99), [*SWEEP, "--out", "r", "--resume"], "schema_version 99"),
    ("T3 settings of an unknown version, replayed", _schema(99), ["simulate", "--from-sweep", "r", "--sample", "1", "--out", "x.npz"], "schema_version 99"),
    ("T3 the controllers as a string, replayed", _edited(controllers="tbc"), [*REPLAY], "records its controllers as 'tbc', not a list"),
    ("T3 settings with a key twice", _settings('{"settings": {}, "settings": {}}'), [*SWEEP, "--out", "r", "--resume"], "'settings' appears twice"),
    ("T3 a gains file with a gain twice", _file("g.json", '{"gains": {"C1": 5, "C1": 7}}'), ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--gains", "g.json", "--out", "x.npz"], "'C1' appears twice"),
    ("T5 a W(0) member declaring 1e15 values", _w0("huge"), ["simulate", "--scenario", "sim-tbc", "--controller", "annc", "--w0", "w.npz", "--out", "x.npz"], "declares shape"),
    ("T7 a held-out seed beyond 64 bits", _nothing, [*TUNE, "--heldout", "2", "--heldout-seed", "99999999999999999999999"], "--heldout-seed"),
    ("T7 a sweep seed beyond 64 bits", _nothing, [*SWEEP, "--seed", "99999999999999999999999", "--out", "s"], "--seed"),
    ("S1 a varied delay that is not whole periods", _nothing, ["sweep", "--scenario", "bench-a", "--controller", "tbc", "--samples", "4", "--vary", "delay=0:0.012", "--out", "s1"], "multiples"),
    ("S2 an empty error window", _nothing, [*TUNE, "--t1", "0.3", "--error-from", "100"], "--error-from"),
    ("S4 a W(0) of 0 nodes", _w0("empty"), ["simulate", "--scenario", "sim-tbc", "--controller", "annc", "--w0", "w.npz", "--out", "x.npz"], "nodes"),
    ("L2 a Sobol design over a zero-width range", _nothing, ["sweep", "--design", "sobol", "--samples", "4", "--vary", "m1=1:1", "--controller", "pid", "--out", "l2"], "LO = HI"),
    ("L4 a continuous delay of 1 ns", _nothing, ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--delay", "1e-9", "--out", "x.npz"], "--delay"),
    ("L5 a degradation curve into a finished sweep", _reproduced_sweep, [*SWEEP, "--radius", "0.1,0.3", "--vary", "m1", "--out", "r"], "ehaarm sweep"),
    ("H2 chunk files larger than the disk", _nothing, [*SWEEP, "--samples", "1000000000", "--out", "s"], "GB free"),
    ("H2 an adaptive run of 1e9 s", _nothing, ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--t1", "1e9", "--save-dt", "1e5", "--out", "x.npz"], "--t1"),
    ("H2 a tuning batch of 1e9 plants", _nothing, [*TUNE, "--batch", "1000000000"], "--batch"),
    ("H2 a CMA-ES population of 1e30", _nothing, [*TUNE, "--method", "cmaes", "--population", "1" + "0" * 30], "--population"),
    ("H2 networks of 1e9 nodes", _nothing, ["pretrain", "--nodes", "1000000000,1000000000", "--steps", "1", "--out", "w.npz"], "--nodes"),
    ("H2 1e12 training steps", _nothing, ["pretrain", "--steps", "1000000000000", "--out", "w.npz"], "--steps"),
    ("H2 a block of 1e30 samples", _nothing, [*SWEEP, "--block", "1" + "0" * 30, "--out", "s"], "--block"),
    ("H2 1e30 worker processes", _nothing, [*SWEEP, "--cpu-workers", "1" + "0" * 30, "--out", "s"], "--cpu-workers"),
    ("H2 1e30 CPU devices", _nothing, [*SWEEP, "--cpu-devices", "1" + "0" * 30, "--out", "s"], "--cpu-devices"),
    ("T7 a tuning seed beyond 64 bits", _nothing, [*TUNE, "--seed", "99999999999999999999999"], "--seed"),
    ("T7 a negative tuning seed", _nothing, [*TUNE, "--seed", "-1"], "--seed"),
    ("T7 a pretraining seed beyond 64 bits", _nothing, ["pretrain", "--seed", "99999999999999999999999", "--out", "w.npz"], "--seed"),
]  # fmt: skip


def _tree(root):
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def compile_seconds():
    """The seconds XLA spent compiling while the test ran (from JAX's monitoring events)."""
    spent = []

    def listen(event, seconds, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            spent.append(seconds)

    jax.monitoring.register_event_duration_secs_listener(listen)
    yield spent
    jax.monitoring.unregister_event_duration_listener(listen)


@pytest.mark.parametrize("case, make, argv, needle", CASES, ids=[c[0] for c in CASES])
def test_refused_in_one_line_before_any_work(
    case, make, argv, needle, done, tmp_path, monkeypatch, capsys, compile_seconds
):
    make(tmp_path, done)
    monkeypatch.chdir(tmp_path)
    before = _tree(tmp_path)
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, err
    assert needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not out, out  # nothing else said
    assert _tree(tmp_path) == before  # nothing written, nothing changed
    assert sum(compile_seconds) < 1.0  # no program of ours was built


# ----------------------------------------------------------------------------- folders
def test_a_folder_command_writes_its_manifest_and_takes_its_own_folder_again(done, tmp_path):
    """A sweep's manifest lists every entry the sweep wrote; the same command may write
    into it again (the sweep then asks for --resume), another may not, and --overwrite
    writes beside the user's files."""
    listed = json.loads((done / ea.MANIFEST).read_text())["files"]
    for p in done.iterdir():
        assert p.name == ea.MANIFEST or any(fnmatch.fnmatchcase(p.name, n) for n in listed)
    ea.OutputFolder(done, "sweep", SWEEP_FILES)  # taken again
    with pytest.raises(ea.EhaarmError, match="outputs of ehaarm sweep"):
        ea.OutputFolder(done, "reproduce", ["REPORT.md"])
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "summary.txt").write_text("my notes")
    with pytest.raises(ea.EhaarmError, match="did not write"):
        ea.OutputFolder(mine, "sweep", SWEEP_FILES)
    folder = ea.OutputFolder(mine, "sweep", SWEEP_FILES, overwrite=True)
    folder.record()
    (mine / "notes.txt").write_text("more notes")  # not a sweep's name: left alone
    ea.OutputFolder(mine, "sweep", SWEEP_FILES)
    (mine / "manifest-less").mkdir()
    with pytest.raises(ea.EhaarmError, match="not one ehaarm wrote"):
        (mine / ea.MANIFEST).write_text('{"command": 3}')
        ea.OutputFolder(mine, "sweep", SWEEP_FILES)


def test_a_foreign_file_of_an_output_name_is_refused_even_with_a_manifest(done, tmp_path):
    shutil.copytree(done, tmp_path / "r")
    doc = json.loads((tmp_path / "r" / ea.MANIFEST).read_text())
    doc["files"].remove("summary.txt")  # as if the user had put it there
    (tmp_path / "r" / ea.MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(ea.EhaarmError, match="'summary.txt'"):
        ea.OutputFolder(tmp_path / "r", "sweep", SWEEP_FILES)


def test_a_folder_name_that_is_not_utf8_is_refused_before_work(tmp_path, capsys):
    bad = str(tmp_path / b"bad\xff\xfe".decode("utf-8", "surrogateescape"))
    assert main([*SWEEP, "--out", bad]) == 2
    err = capsys.readouterr().err
    assert "not UTF-8" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ea.EhaarmError, match="not UTF-8"):
        ea.OutputFolder(bad, "sweep", SWEEP_FILES)


def test_radii_that_print_alike_get_folders_of_their_own(tmp_path):
    a, b = radius_folder(tmp_path, 0.1000001), radius_folder(tmp_path, 0.1000002)
    assert a != b and float(a.name.split("_")[1]) == 0.1000001
    assert radius_folder(tmp_path, 0.1).name == "radius_0.1"


# ----------------------------------------------------------------------------- files read
def test_a_chunk_missing_a_key_or_short_is_recomputed(done, tmp_path):
    cfg = sw.SweepConfig(**SMALL)
    digest = json.loads((done / "sweep.json").read_text())["settings_digest"]
    path = done / "chunks" / "pid_000000.npz"
    arrays, meta = ea._io.load_npz(path, "sweep chunk")
    assert _read_chunk(path, cfg, 0, "pid", digest) is not None
    for damage in ("drop t_contact", "short min_margin"):
        bad = dict(arrays)
        if damage == "drop t_contact":
            del bad["t_contact"]
        else:
            bad["min_margin"] = bad["min_margin"][:1]
        p = tmp_path / f"{damage.split()[1]}.npz"
        ea._io.save_npz(p, bad, meta, "sweep chunk")
        assert _read_chunk(p, cfg, 0, "pid", digest) is None, damage
    p = tmp_path / "huge.npz"
    _huge_npy(p, "min_margin")
    assert _read_chunk(p, cfg, 0, "pid", digest) is None
    assert settings_digest(json.loads((done / "sweep.json").read_text())["settings"]) == digest


def test_every_json_output_is_strict(done):
    """No bare NaN or Infinity (not JSON) in what a sweep writes: a strict reader takes it."""
    for name in ("summary.json", "failures.json", "sweep.json", ea.MANIFEST):
        ea.read_json(done / name, name)
    text = ea.json_text({"a": float("nan"), "b": [np.float32("inf"), 1.5], "c": np.arange(2)})
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": [0, 1]}


# ----------------------------------------------------------------------------- the library
@pytest.mark.parametrize(
    "gains, needle",
    [
        ({"kp": -1}, "positive"),
        ({"kp": float("nan")}, "positive"),
        ({"kp": [1, 2, 3]}, "per joint"),
    ],
)
def test_set_gains_refuses_what_a_gains_file_refuses(gains, needle):
    with pytest.raises(ea.EhaarmError, match=needle):
        ea.set_gains(ea.PID(), gains)


@pytest.mark.parametrize("indices", [[-1], [2**33], [0.5], 3])
def test_sample_indices_outside_the_keys_are_refused(indices):
    with pytest.raises(ea.EhaarmError, match="sample indices"):
        sw.sample_factors(sw.VarySpec(("m1",), (0.5,), (1.5,)), 0, indices)


def test_a_varied_delay_is_drawn_and_recorded_in_whole_periods():
    """bench-a's 5 ms period: delay=0:0.01 takes 0, 5 and 10 ms, each about a third of the
    samples (binomial: 3 sigma), and the recorded factors are those values exactly."""
    cfg = sw.SweepConfig(
        scenario="bench-a", controllers=("tbc",), samples=3000, vary=sw.VarySpec(
            ("delay", "m1"), (0.0, 0.8), (0.01, 1.2), paper_sample0=False
        )
    )  # fmt: skip
    f = sw.sample_factors(cfg.vary, cfg.seed, np.arange(cfg.samples))
    values, counts = np.unique(f[:, 0], return_counts=True)
    np.testing.assert_array_equal(values, [0.0, 0.005, 0.01])
    assert np.all(np.abs(counts - 1000) < 3 * np.sqrt(3000 * (1 / 3) * (2 / 3)))
    assert len(np.unique(f[:, 1])) == 3000  # the other factor stays continuous


def test_a_numpy_integer_is_an_integer(done):
    assert sw.replay_sample(done, np.int64(1)).sample == 1
    assert sw.SweepConfig(**{**SMALL, "samples": np.int64(4), "seed": np.uint32(0)}).seed == 0


def test_a_destination_where_nothing_can_be_written_is_refused_before_any_work(
    tmp_path, monkeypatch, capsys
):
    """Permission bits do not tell (a root user on a read-only file system): the commands try
    to create a file where their outputs go, and refuse in one line if they cannot."""
    import ehaarm._io as io_

    def refuse(*a, **kw):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(io_.tempfile, "mkstemp", refuse)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ea.EhaarmError, match="cannot write in .*Permission denied"):
        ea.check_writable(tmp_path / "new" / "folder", "output folder")
    for argv in ([*SWEEP, "--out", "s"], [*TUNE[:-1], "g.json"], ["pretrain", "--out", "w.npz"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "cannot write in" in err and len(err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
