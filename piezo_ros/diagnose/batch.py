"""piezo-diagnose batch: a lab's archive of sim/real pairs, diagnosed in parallel.

Every pair goes through the single-pair command's own ``run`` (same reading, same Diagnoser,
same JSON and report), so a batch row and ``piezo-diagnose --sim .. --real ..`` agree. Pairs
come from a manifest (CSV or YAML) or from two folders paired by file name. The task function
never raises: a pair that cannot be diagnosed (missing file, bad data) becomes a failed row
with its reason, and the other pairs are kept.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "DASK_HINT",
    "SUMMARY_FIELDS",
    "Pair",
    "diagnose_pair",
    "pairs_from_folders",
    "print_progress",
    "read_manifest",
    "run_batch",
    "write_summary",
]

DASK_HINT = 'the --scheduler option needs dask.distributed: pip install "dask[distributed]"'
SUMMARY_FIELDS = (
    "pair",
    "status",
    "verdict",
    "effects",
    "holdout_rmse_before",
    "holdout_rmse_after",
    "holdout_gain",
    "time_s",
    "reason",
)
RECORD_SUFFIXES = ("", ".mcap", ".db3", ".csv")


@dataclass(frozen=True)
class Pair:
    """One sim/real pair and how to read it (selectors as in the single command)."""

    name: str
    sim: str
    real: str
    inputs: tuple[str, ...]
    output: str
    model: str = ""
    unit: str = "auto"
    fraction: float = 0.6
    max_order: int = 40


@dataclass
class Row:
    """A pair's line in the summary; ``reason`` says why a failed pair failed."""

    pair: str
    status: str
    verdict: str = ""
    effects: list[str] = field(default_factory=list)
    holdout_rmse_before: float | None = None
    holdout_rmse_after: float | None = None
    holdout_gain: float | None = None
    time_s: float = 0.0
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _split_inputs(value: str | Sequence[Any] | None) -> tuple[str, ...]:
    """Inputs as a list (YAML) or one string with ``;`` or ``|`` between selectors (CSV)."""
    if value is None:
        return ()
    if isinstance(value, str):
        parts = value.replace("|", ";").split(";")
    else:
        parts = [str(v) for v in value]
    return tuple(p.strip() for p in parts if p.strip())


def _resolve(path: str, base: Path) -> str:
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else base / p)


def _pair_from_entry(
    entry: Mapping[str, Any], defaults: Mapping[str, Any], base: Path, index: int
) -> Pair:
    """A manifest row over the global defaults; a missing key is a clear ValueError."""
    merged = {**defaults, **{k: v for k, v in entry.items() if v not in (None, "")}}
    for key in ("sim", "real", "output"):
        if not merged.get(key):
            msg = f"manifest entry {index + 1}: no {key!r}"
            raise ValueError(msg)
    inputs = _split_inputs(merged.get("input", merged.get("inputs")))
    if not inputs:
        msg = f"manifest entry {index + 1}: no 'input' selector"
        raise ValueError(msg)
    name = str(merged.get("name") or Path(str(merged["real"])).stem or f"pair{index + 1}")
    model = str(merged.get("model") or "")
    return Pair(
        name=name,
        sim=_resolve(str(merged["sim"]), base),
        real=_resolve(str(merged["real"]), base),
        inputs=inputs,
        output=str(merged["output"]).strip(),
        model=_resolve(model, base) if model else "",
        unit=str(merged.get("unit") or "auto"),
        fraction=float(merged.get("fraction") or 0.6),
        max_order=int(merged.get("max_order") or 40),
    )


def read_manifest(path: str | Path, defaults: Mapping[str, Any] | None = None) -> list[Pair]:
    """Pairs from a CSV (header: name, sim, real, input, output[, model, unit, ...]) or a YAML
    (``defaults:`` mapping + ``pairs:`` list). Relative paths are relative to the manifest;
    ``defaults`` (e.g. selectors from the command line) fill what a row leaves empty."""
    path = Path(path)
    base = path.parent
    glob: dict[str, Any] = dict(defaults or {})
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        if isinstance(doc, list):
            entries: list[Mapping[str, Any]] = doc
        elif isinstance(doc, dict):
            glob.update(doc.get("defaults") or {})
            entries = doc.get("pairs") or []
        else:
            msg = f"{path}: a YAML manifest is a list of pairs or a mapping with 'pairs'"
            raise ValueError(msg)
    else:
        with path.open(newline="", encoding="utf-8") as fh:
            entries = [
                {k.strip(): (v or "").strip() for k, v in row.items() if k}
                for row in csv.DictReader(fh)
            ]
    pairs = [_pair_from_entry(e, glob, base, i) for i, e in enumerate(entries)]
    names = [p.name for p in pairs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        msg = f"{path}: pair names appear twice: {', '.join(dup)}"
        raise ValueError(msg)
    return pairs


def _record_key(p: Path) -> str | None:
    """The pairing key of a folder entry: its name without a record suffix."""
    if p.name.startswith("."):
        return None
    if p.is_dir():
        return p.name
    return p.stem if p.suffix.lower() in RECORD_SUFFIXES[1:] else None


def pairs_from_folders(
    sim_dir: str | Path, real_dir: str | Path, defaults: Mapping[str, Any]
) -> list[Pair]:
    """Pair the records of two folders by name (bag directories, .mcap/.db3 or .csv files).
    A record present in one folder only becomes a pair whose missing side fails clearly."""
    found: dict[str, dict[str, Path]] = {}
    for side, folder in (("sim", Path(sim_dir)), ("real", Path(real_dir))):
        if not folder.is_dir():
            msg = f"{side} folder {str(folder)!r} does not exist"
            raise FileNotFoundError(msg)
        for p in sorted(folder.iterdir()):
            key = _record_key(p)
            if key is not None:
                found.setdefault(key, {})[side] = p
    pairs = []
    for i, key in enumerate(sorted(found)):
        sides = found[key]
        entry = {
            "name": key,
            "sim": str(sides.get("sim", Path(sim_dir) / key)),
            "real": str(sides.get("real", Path(real_dir) / key)),
        }
        pairs.append(_pair_from_entry(entry, defaults, Path.cwd(), i))
    return pairs


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def _args_for(pair: Pair, out_dir: Path) -> argparse.Namespace:
    """The single command's arguments for this pair (its JSON and report under out_dir)."""
    d = out_dir / pair.name
    return argparse.Namespace(
        sim=pair.sim,
        real=pair.real,
        input=list(pair.inputs),
        output=pair.output,
        model=pair.model or None,
        json=str(d / "result.json"),
        report=str(d / "report"),
        patch=None,
        fraction=pair.fraction,
        max_order=pair.max_order,
        unit=pair.unit,
        progress=False,
        pair=None,  # one pair per row (the single command's --pair joins several)
    )


def diagnose_pair(pair: Pair, out_dir: str | Path) -> dict[str, Any]:
    """Diagnose one pair with the single command's ``run``; never raises (a worker on a pool
    or a dask cluster returns a failed row instead, so no other pair is lost)."""
    from piezo_ros.cli.diagnose import run

    t0 = time.perf_counter()
    try:
        # The single command draws a bar when stderr is a terminal: keep workers quiet.
        with contextlib.redirect_stderr(io.StringIO()):
            data = run(_args_for(pair, Path(out_dir)))
    except Exception as exc:  # any failure of one pair is that pair's row
        dt = time.perf_counter() - t0
        return Row(pair.name, "failed", time_s=dt, reason=_reason(exc)).to_json()
    s = data["summary"]
    before, after = s.get("holdout_rmse_before"), s.get("holdout_rmse_after")
    gain = before / after if before and after else None
    return Row(
        pair=pair.name,
        status="ok",
        verdict="mismatch" if data["mismatch"] else "no mismatch",
        effects=[e["name"] for e in data["effects"]],
        holdout_rmse_before=before,
        holdout_rmse_after=after,
        holdout_gain=gain,
        time_s=time.perf_counter() - t0,
    ).to_json()


def print_progress(done: int, total: int, row: Mapping[str, Any]) -> None:
    what = ", ".join(row["effects"]) or row["verdict"] if row["status"] == "ok" else row["reason"]
    sys.stderr.write(f"[{done}/{total}] {row['pair']}: {row['status']} {what}\n")
    sys.stderr.flush()


def _failed(pair: Pair, exc: BaseException) -> dict[str, Any]:
    return Row(pair.name, "failed", reason=f"worker lost: {_reason(exc)}").to_json()


def _on_pool(pairs: Sequence[Pair], out: Path, jobs: int) -> Iterator[dict[str, Any]]:
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(diagnose_pair, p, out): p for p in pairs}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # a crashed worker fails its pair only
                yield _failed(futures[fut], exc)


def _on_dask(pairs: Sequence[Pair], out: Path, address: str) -> Iterator[dict[str, Any]]:
    try:
        # dask is an optional extra: absent from a plain install, so mypy may not see it.
        import dask.distributed as dd  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        raise RuntimeError(DASK_HINT) from None
    with dd.Client(address) as client:
        futures = [client.submit(diagnose_pair, p, str(out), pure=False) for p in pairs]
        owner = {f.key: p for f, p in zip(futures, pairs, strict=True)}
        for fut in dd.as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # a lost worker fails its pair only
                yield _failed(owner[fut.key], exc)


def run_batch(
    pairs: Sequence[Pair],
    out_dir: str | Path,
    *,
    jobs: int = 0,
    scheduler: str | None = None,
    progress: Callable[[int, int, Mapping[str, Any]], None] | None = print_progress,
) -> list[dict[str, Any]]:
    """Diagnose every pair; rows in the pairs' order. ``jobs`` 1: in this process, 0: one
    worker per core; ``scheduler``: a dask.distributed address instead of the local pool."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: Iterable[dict[str, Any]]
    if scheduler:
        rows = _on_dask(pairs, out, scheduler)
    elif jobs == 1 or len(pairs) <= 1:
        rows = (diagnose_pair(p, out) for p in pairs)
    else:
        rows = _on_pool(pairs, out, min(jobs or os.cpu_count() or 1, len(pairs)))
    by_name: dict[str, dict[str, Any]] = {}
    for row in rows:
        by_name[row["pair"]] = row
        if progress is not None:
            progress(len(by_name), len(pairs), row)
    return [by_name[p.name] for p in pairs]


def _cell(v: Any) -> str:
    if isinstance(v, list):
        return ", ".join(v) or "none"
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def write_summary(rows: Sequence[Mapping[str, Any]], out_dir: str | Path) -> tuple[Path, Path]:
    """summary.csv (SI units, seconds) and summary.md in out_dir, plus summary.json."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "summary.csv", out / "summary.md"
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(SUMMARY_FIELDS)
        for r in rows:
            w.writerow([";".join(r[k]) if k == "effects" else r[k] for k in SUMMARY_FIELDS])
    ok = sum(r["status"] == "ok" for r in rows)
    lines = [
        f"# piezo-diagnose batch: {len(rows)} pairs, {ok} diagnosed, {len(rows) - ok} failed",
        "",
        "| " + " | ".join(SUMMARY_FIELDS) + " |",
        "|" + "---|" * len(SUMMARY_FIELDS),
    ]
    lines += ["| " + " | ".join(_cell(r[k]) for k in SUMMARY_FIELDS) + " |" for r in rows]
    lines += ["", "Held-out gain: held-out RMSE before / after the fitted effects."]
    md_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out / "summary.json").write_text(json.dumps({"pairs": list(rows)}, indent=2), "utf-8")
    return csv_path, md_path
