"""What a converter found and assumed, as a dataclass and as the dataset's ``README.md``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...report.text import fmt_value as _fmt


@dataclass
class ConversionReport:
    """Findings, assumptions and warnings of one conversion.

    Attributes
    ----------
    name : str
        Dataset name (as in ``dataset.yaml``).
    source : str
        Source folder that was read.
    out_dir : str
        Dataset folder that was written.
    time_base : str
        What ``t_s`` means in every file of the dataset.
    counts : dict of str to int
        Rows written / found (e.g. ``imu``, ``gnss``, ``truth``, ``gnss_sigma_floored``).
    rates_hz : dict of str to float
        Nominal rates written to ``dataset.yaml`` (``imu``, ``gnss``).
    imu_axes : str or list of list of float
        ``imu.axes`` as written (letters or the 3x3 ``R_bs``, rows = body FLU axes).
    time_offsets_s : dict of str to float
        Clock offsets found (``t_dataset = t_sensor + offset``) by each method, in seconds.
    figures : dict of str to Any
        Other measured figures (sampling jitter, noise at rest, mounting angles, ...).
    findings : list of str
        What the data showed (units, axes, conventions) with the evidence.
    assumptions : list of str
        Everything assumed rather than measured.
    warnings : list of str
        Problems found while converting, and the readers' notes on the written dataset.
    sources : list of str
        Upstream files whose figures were used.
    """

    name: str
    source: str
    out_dir: str
    time_base: str
    counts: dict[str, int] = field(default_factory=dict)
    rates_hz: dict[str, float] = field(default_factory=dict)
    imu_axes: Any = None
    time_offsets_s: dict[str, float] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    findings: list[str] = field(default_factory=list)
    assumptions: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)

    def to_markdown(self, title: str | None = None, intro: str = "") -> str:
        """The report as Markdown (the body of the dataset's ``README.md``)."""
        out = [f"# {title or self.name}", ""]
        if intro:
            out += [intro.strip(), ""]
        out += ["Written by `fgnav.io.converters`; frames and units as in `docs/dataset-format.md`.", ""]
        out += [f"- source: `{self.source}`", f"- time base: {self.time_base}"]
        for k, v in self.rates_hz.items():
            out.append(f"- {k} nominal rate: {v:g} Hz")
        for k, v in self.counts.items():
            out.append(f"- {k}: {v}")
        out.append(f"- imu.axes: `{_fmt(self.imu_axes)}`")
        out.append("")
        if self.time_offsets_s:
            out += ["## Time offsets", "", "`t_s = t_sensor + offset`", ""]
            out += [f"- {k}: {v:+.4f} s" for k, v in self.time_offsets_s.items()]
            out.append("")
        for head, items in (("Findings", self.findings), ("Assumptions", self.assumptions),
                            ("Warnings", self.warnings), ("Upstream sources", self.sources)):
            if items:
                out += [f"## {head}", ""] + [f"- {s}" for s in items] + [""]
        if self.figures:
            out += ["## Measured figures", ""]
            out += [f"- {k}: {_fmt(v)}" for k, v in self.figures.items()]
            out.append("")
        return "\n".join(out)


def write_converted(out, cfg, imu_table, gnss, truth, rep: ConversionReport, intro: str) -> ConversionReport:
    """Write a converted dataset, read it back through fgnav's validating reader, add its README.

    Reading back proves the dataset is accepted as written; the reader's warnings and the body-frame
    mean specific force go into the report (a quick check of the axes).
    """
    from .. import atomic
    from ..dataset import read_dataset, write_dataset

    out = Path(out)
    write_dataset(out, cfg, imu_table, gnss, truth)
    rec = read_dataset(out)
    rep.warnings += list(rec.notes)
    rep.figures["read_dataset mean body specific force [m/s^2]"] = rec.imu.accel_mps2.mean(axis=0).round(4).tolist()
    atomic.write_text(out / "README.md", rep.to_markdown(title=f"{cfg.name} (fgnav dataset)", intro=intro))
    return rep
