"""Damaged bags: truncation, a writer killed with SIGKILL, corrupted bytes (fuzz).

The rule: never a traceback; either a BagError (PartialReadError carries what was readable)
or data, and data from a truncated file is an exact prefix of what was written.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import BagWriter, PartialReadError, bag_info, make_typestore, read_series
from piezo_ros.cli.bag import main as cli_main
from piezo_ros.errors import BagError

TS = make_typestore()
REPO = Path(__file__).resolve().parents[1]
SEL = ["/stage/command", "/stage/joint_states.position[0]"]


def write_chunked(path: Path, storage: str, chunks: int, per_chunk: int) -> list[int]:
    """Write ``chunks`` x ``per_chunk`` samples, flushing after each block; return file sizes."""
    sizes = []
    w = BagWriter(path, storage=storage, typestore=TS).open()
    w.add_topic("/stage/command", "std_msgs/msg/Float64")
    w.add_topic("/stage/joint_states", "sensor_msgs/msg/JointState")
    k = 0
    for _ in range(chunks):
        for _ in range(per_chunk):
            w.write("/stage/command", 1000 + k, w.new_message("/stage/command", data=float(k)))
            js = w.new_message("/stage/joint_states", position=np.array([1e-6 * k]))
            js.header.stamp.nanosec = 1000 + k
            w.write("/stage/joint_states", 1000 + k, js)
            k += 1
        w.flush()
        sizes.append(
            (path / f"{path.name}.{'mcap' if storage == 'mcap' else 'db3'}").stat().st_size
        )
    w.close()
    return sizes


def test_truncated_mcap_gives_exactly_the_complete_chunks(tmp_path: Path) -> None:
    """Cutting the file inside chunk i+1 leaves chunks 0..i: (i + 1) * per_chunk samples."""
    per = 50
    src = tmp_path / "src"
    sizes = write_chunked(src, "mcap", chunks=6, per_chunk=per)
    data = (src / "src.mcap").read_bytes()
    for i in range(len(sizes) - 1):
        cut = tmp_path / f"cut{i}"
        cut.mkdir()
        shutil.copy(src / "metadata.yaml", cut / "metadata.yaml")
        (cut / "src.mcap").write_bytes(data[: sizes[i] + 37])  # 37 bytes into the next chunk
        with pytest.raises(PartialReadError, match=r"truncated|corrupt") as info:
            read_series(cut, SEL)
        got = info.value.partial["/stage/command"].values
        np.testing.assert_array_equal(got, np.arange((i + 1) * per, dtype=float))
        pos = info.value.partial["/stage/joint_states.position[0]"].values
        np.testing.assert_array_equal(pos, 1e-6 * np.arange((i + 1) * per))


def test_info_on_truncated_bag_lists_counts_and_the_problem(tmp_path: Path) -> None:
    """bag_info never raises on damage: it counts what is there and says what is wrong."""
    src = tmp_path / "src"
    sizes = write_chunked(src, "mcap", chunks=3, per_chunk=40)
    path = src / "src.mcap"
    path.write_bytes(path.read_bytes()[: sizes[1] + 5])
    info = bag_info(src)
    counts = {t.name: t.count for t in info.topics}
    assert counts == {"/stage/command": 80, "/stage/joint_states": 80}
    assert not info.complete
    assert any("metadata.yaml says 120 messages, read 80" in p for p in info.problems)


KILL_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    sys.path.insert(0, {repo!r})
    from piezo_ros.bag import BagWriter
    w = BagWriter({path!r}, storage={storage!r}).open()
    w.add_topic("/stage/command", "std_msgs/msg/Float64")
    for k in range({flushed}):
        w.write("/stage/command", 1000 + k, w.new_message("/stage/command", data=float(k)))
    w.flush()
    for k in range({flushed}, {flushed} + {unflushed}):
        w.write("/stage/command", 1000 + k, w.new_message("/stage/command", data=float(k)))
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_writer_killed_with_sigkill_keeps_everything_flushed(tmp_path: Path, storage: str) -> None:
    """A real SIGKILL after flush(): every flushed message reads back, in order."""
    path = tmp_path / "killed"
    flushed, unflushed = 3000, 700
    script = KILL_SCRIPT.format(
        repo=str(REPO), path=str(path), storage=storage, flushed=flushed, unflushed=unflushed
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, timeout=60, check=False
    )
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    assert not (path / "metadata.yaml").exists()
    with pytest.raises(PartialReadError, match=r"no metadata\.yaml") as info:
        read_series(path, ["/stage/command"])
    values = info.value.partial["/stage/command"].values
    assert flushed <= values.size <= flushed + unflushed
    np.testing.assert_array_equal(values, np.arange(values.size, dtype=float))


def test_sqlite_writer_killed_mid_transaction_reads_the_committed_rows(tmp_path: Path) -> None:
    """Enough uncommitted rows to spill SQLite's cache: a hot journal is left behind.

    Reading rolls it back in a temporary copy (the bag itself is not modified) and gives
    exactly the committed rows.
    """
    path = tmp_path / "hot"
    script = KILL_SCRIPT.format(
        repo=str(REPO), path=str(path), storage="sqlite3", flushed=2000, unflushed=80000
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, timeout=60, check=False
    )
    assert proc.returncode == -9, proc.stderr.decode()[-2000:]
    journal = path / "hot.db3-journal"
    assert journal.exists() and journal.stat().st_size > 0
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    out = read_series(path, ["/stage/command"], allow_partial=True)["/stage/command"]
    np.testing.assert_array_equal(out.values, np.arange(2000, dtype=float))
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before


def test_maybe_flush_flushes_only_after_the_interval(tmp_path: Path) -> None:
    """maybe_flush(now) is a no-op before max_flush_interval has passed, a flush after."""
    w = BagWriter(tmp_path / "b", max_flush_interval=0.5).open()
    w.add_topic("/a/command", "std_msgs/msg/Float64")
    w.write("/a/command", 1, w.new_message("/a/command", data=1.0))
    start = w._last_flush
    file = tmp_path / "b" / "b.mcap"
    size0 = file.stat().st_size
    assert not w.maybe_flush(start + 0.49)
    assert file.stat().st_size == size0
    assert w.maybe_flush(start + 0.5)
    assert file.stat().st_size > size0
    w.close()


# ------------------------------------------------------------------ fuzz


def _reference(tmp_path: Path, storage: str) -> tuple[Path, dict[str, np.ndarray]]:
    src = tmp_path / f"ref_{storage}"
    write_chunked(src, storage, chunks=4, per_chunk=15)
    ref = read_series(src, SEL)
    return src, {k: v.values for k, v in ref.items()}


def _mutate(src: Path, dst: Path, rng: np.random.Generator) -> str:
    shutil.copytree(src, dst)
    files = sorted(p for p in dst.iterdir() if p.suffix in (".mcap", ".db3"))
    target = files[0] if rng.random() < 0.85 else dst / "metadata.yaml"
    data = bytearray(target.read_bytes())
    if rng.random() < 0.5:
        cut = int(rng.integers(0, len(data)))
        target.write_bytes(bytes(data[:cut]))
        return f"truncate {target.name} at {cut}"
    n = int(rng.integers(1, 20))
    where = rng.integers(0, len(data), size=n)
    for i in where:
        data[int(i)] ^= int(rng.integers(1, 256))
    target.write_bytes(bytes(data))
    return f"flip {n} bytes of {target.name}"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_fuzz_corrupted_bags_never_raise_anything_but_bag_errors(
    tmp_path: Path, storage: str, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    """150 random truncations and byte flips per storage: BagError or data, never a crash.

    Truncated storage files must give a prefix of the original samples.
    """
    src, ref = _reference(tmp_path, storage)
    outcomes = {"ok": 0, "partial": 0, "error": 0}
    for trial in range(150):
        dst = tmp_path / f"fuzz{trial}"
        what = _mutate(src, dst, rng)
        try:
            out = read_series(dst, SEL, allow_partial=True)
        except BagError:
            outcomes["error"] += 1
        else:
            outcomes["partial" if len(out[SEL[0]]) < len(ref[SEL[0]]) else "ok"] += 1
            for key, series in out.items():
                assert len(series) <= len(ref[key]), what
                if what.startswith("truncate") and not what.endswith("metadata.yaml"):
                    n = len(series)
                    np.testing.assert_array_equal(series.values, ref[key][:n], err_msg=what)
        with contextlib.suppress(BagError):
            bag_info(dst)
        if trial % 10 == 0:
            code = cli_main(["info", str(dst)])
            err = capsys.readouterr().err
            assert "Traceback" not in err, what
            assert code in (0, 1), what
            assert code == 0 or err.strip().startswith("piezo-bag: error:"), (what, err)
        shutil.rmtree(dst)
    # The fuzz must exercise both outcomes, else it tests nothing.
    assert outcomes["error"] + outcomes["partial"] > 10, outcomes
    assert outcomes["ok"] + outcomes["partial"] > 10, outcomes


def test_garbage_file_named_mcap_is_a_bag_error(tmp_path: Path) -> None:
    """A text file with the right suffix: one clear error."""
    d = tmp_path / "fake"
    d.mkdir()
    (d / "fake.mcap").write_text("hello, not a bag\n")
    with pytest.raises(BagError, match="not an MCAP file"):
        read_series(d, SEL)
    os.chmod(d / "fake.mcap", 0o644)
