"""``mfswarm report``: a post-flight report from a telemetry log.

:func:`make_report` reads a tlog (:func:`mfbase.mavlink.read_tlog`: the ground station's, MAVProxy's
or any other), works out what the swarm did (:func:`gcs.report.analysis.analyse`) and writes
``report.html`` (one self-contained page, figures inline) plus the figures as PNGs into the
output directory, each file atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mfbase.errors import MfswarmError
from mfbase.mavlink import read_tlog

from .analysis import Flight, analyse

__all__ = ["Flight", "analyse", "make_report"]


def make_report(tlog_path: str | os.PathLike[str], out_dir: str | os.PathLike[str], *,
                repertoire: Any = None, repertoire_text: str = "none",
                audit_path: str | os.PathLike[str] | None = None) -> tuple[Path, Flight]:
    """Write the report of ``tlog_path`` into ``out_dir``; returns (the page, the analysis).

    Raises:
        mfbase.mavlink.TlogError: the file is not a readable tlog.
        MfswarmError: the output directory cannot be written.
    """
    from repertoires.repertoire import RepertoireError, atomic_write

    from . import figures as fig
    from .page import render

    tlog = read_tlog(tlog_path)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MfswarmError(f"--out {out}: cannot create it ({exc.strerror})") from None
    flight = analyse(tlog, repertoire, Path(audit_path) if audit_path else None)
    scn = repertoire.scenario if repertoire is not None else None
    end_t = scn.time.end_snapshot_s if scn else None
    figs = {"trajectories.png": fig.trajectories(flight), "timeline.png": fig.timeline(flight),
            "link.png": fig.link_loss(flight)}
    for k, seg in enumerate(flight.swarm_segments):
        figs[f"descriptors-{k + 1}.png"] = fig.descriptors(seg, end_t)
    images = {name: fig.png(f) for name, f in figs.items() if f is not None}
    page = render(flight, images, end_t, repertoire_text)
    try:
        for name, data in images.items():
            atomic_write(out / name, lambda f, d=data: f.write(d))
        atomic_write(out / "report.html", lambda f: f.write(page.encode("utf-8")))
    except (OSError, RepertoireError) as exc:
        raise MfswarmError(f"--out {out}: cannot write the report ({exc})") from None
    return out / "report.html", flight
