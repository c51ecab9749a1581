"""piezo-bag: every verb on good input, and one clear line (never a traceback) on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import write_series_bag
from piezo_ros.cli.bag import build_parser, main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    """A 1 kHz 'hysteresis' run: position lags a sine command; sample 300..302 missing."""
    k = np.delete(np.arange(1000), [300, 301, 302])
    t = k / 1000.0
    u = np.sin(2 * np.pi * 2 * t)
    y = 1e-6 * np.sin(2 * np.pi * 2 * t - 0.3)
    write_series_bag(
        tmp_path / "run",
        t,
        {"/stage/command": u, "/stage/joint_states.position[0]": y},
        t0_ns=5 * 10**9,
    )
    return tmp_path / "run"


def test_info_reports_counts_rate_gaps_and_drops(
    bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The three missing samples show as one gap and three drops at 1 kHz."""
    assert main(["info", str(bag), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    js = next(t for t in data["topics"] if t["name"] == "/stage/joint_states")
    assert js["count"] == 997
    assert js["rate_hz"] == pytest.approx(1000.0, rel=1e-6)
    assert js["gaps"] == 1
    assert js["drops"] == 3
    assert js["max_interval_s"] == pytest.approx(0.004, abs=1e-9)
    assert data["storage_id"] == "mcap"
    assert data["version"] == 9
    assert data["duration_s"] == pytest.approx(0.999, abs=1e-9)
    assert main(["info", str(bag)]) == 0
    text = capsys.readouterr().out
    assert "Topic: /stage/command | Type: std_msgs/msg/Float64 | Count: 997" in text
    assert "Storage id:        mcap" in text


def test_plot_time_and_xy_write_pngs(bag: Path, tmp_path: Path) -> None:
    """Time plot and X-Y loop: PNG files with the figure size asked for."""
    import matplotlib.image as mpimg

    for extra, name in (([], "t.png"), (["--xy"], "xy.png")):
        out = tmp_path / name
        assert (
            main(
                [
                    "plot",
                    str(bag),
                    "/stage/command",
                    "/stage/joint_states.position[0]",
                    "-o",
                    str(out),
                    *extra,
                ]
            )
            == 0
        )
        assert out.read_bytes()[:8] == PNG_MAGIC
    assert mpimg.imread(tmp_path / "t.png").shape[:2] == (int(2.4 * 2 * 110 + 0.8 * 110), 990)


def test_compare_prints_rms_difference(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bag against a copy with +0.1 V offset: rms(A - B) = 0.1 V."""
    k = np.arange(1000)
    t = k / 1000.0
    write_series_bag(
        tmp_path / "other", t, {"/stage/command": np.sin(2 * np.pi * 2 * t) + 0.1}, t0_ns=9 * 10**9
    )
    out = tmp_path / "cmp.png"
    assert (
        main(["compare", str(bag), str(tmp_path / "other"), "/stage/command", "-o", str(out)]) == 0
    )
    line = next(x for x in capsys.readouterr().out.splitlines() if "rms" in x)
    assert float(line.split("=")[1].split()[0]) == pytest.approx(0.1, rel=1e-9)
    assert out.read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (["info", "{tmp}/missing"], "no such bag"),
        (["export", "{bag}", "/stage/nope.data", "-o", "{tmp}/x.csv"], "is not in"),
        (["export", "{bag}", "/stage/joint_states.posit[0]", "-o", "{tmp}/x.csv"], "has no field"),
        (["export", "{bag}", "stage/command", "-o", "{tmp}/x.csv"], "absolute topic"),
        (["export", "{bag}", "/stage/command", "-o", "{tmp}/x.txt"], r"must end in \.csv or \.npz"),
        (["export", "{bag}", "/stage/command", "-o", "{tmp}/no/dir/x.csv"], "does not exist"),
        (["plot", "{bag}", "/stage/command", "-o", "{tmp}/x.png", "--xy"], "at least two"),
        (["plot", "{bag}", "/stage/joint_states", "-o", "{tmp}/x.png"], "0 numeric fields"),
        (
            [
                "import",
                "{tmp}/nothing.csv",
                "-o",
                "{tmp}/b",
                "--rate",
                "10",
                "--map",
                "/a/command=u",
            ],
            "no such file",
        ),
        (
            ["import", "{bag}/run.mcap", "-o", "{tmp}/b", "--rate", "10", "--map", "/a/command=u"],
            "unknown data file type",
        ),
        (
            ["compare", "{bag}", "{tmp}/missing", "/stage/command", "-o", "{tmp}/c.png"],
            "no such bag",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_1(
    argv: list[str], pattern: str, bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each mistake: exit 1, exactly one stderr line 'piezo-bag: error: ...', no traceback."""
    import re

    code = main([a.format(bag=bag, tmp=tmp_path) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1, err
    assert err[0].startswith("piezo-bag: error: ")
    assert re.search(pattern, err[0]), err[0]


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["frobnicate"],
        ["export", "b", "/a.b"],
        ["export", "b", "/a.b", "-o", "x.csv", "--resample", "-3"],
        ["import", "x.csv", "-o", "b", "--map", "/a/b.c=u"],
    ],
)
def test_usage_errors_exit_2_without_traceback(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """argparse errors: usage plus one error line, exit 2."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("piezo-bag")


def test_damaged_bag_exports_what_is_readable_and_exits_1(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No metadata.yaml: a warning line, the CSV written with every sample, exit 1."""
    (bag / "metadata.yaml").unlink()
    out = tmp_path / "x.csv"
    assert main(["export", str(bag), "/stage/command", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "warning" in err and "no metadata.yaml" in err
    assert len(out.read_text().splitlines()) == 1 + 997


def test_help_lists_every_verb(capsys: pytest.CaptureFixture[str]) -> None:
    """--help exits 0 and names the five verbs."""
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in ("info", "plot", "export", "import", "compare"):
        assert verb in out
    assert build_parser().prog == "piezo-bag"
