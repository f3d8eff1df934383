"""Command-line helpers shared by ``fgnav compare`` and ``fgnav montecarlo``, kept apart from
:mod:`fgnav.compare` so that building the parser (``fgnav --help``) imports nothing heavy."""
from __future__ import annotations


def add_shared_arguments(q, parse_outage) -> None:
    """Arguments of ``fgnav run`` that set the RunOptions every compared method shares, plus the methods."""
    q.add_argument("--options", help="YAML file with run options (see fgnav.options.RunOptions)")
    q.add_argument("--keyframe-interval", type=float, metavar="S", help="largest interval between keyframes [s] (default 1)")
    q.add_argument("--bias-interval", type=float, metavar="S", help="spacing of the graph's IMU bias nodes [s] (default 10)")
    q.add_argument("--no-gnss-velocity", action="store_true", help="ignore GNSS velocity columns")
    q.add_argument("--robust", choices=["none", "huber", "cauchy"],
                   help="robust kernel on the graph's GNSS residuals (default huber); the EKF/RTS follow it with "
                        "S2 gating unless --gating says otherwise")
    q.add_argument("--robust-threshold", type=float, metavar="SIGMAS", help="kernel threshold in sigmas (default 5)")
    q.add_argument("--outage", type=parse_outage, action="append", metavar="START:DURATION",
                   help="withhold GNSS from START for DURATION seconds (repeatable)")
    q.add_argument("--gating", choices=["auto", "none", "s2"], default="auto",
                   help="GNSS innovation gating of the EKF/RTS (default auto: s2 when the graph uses a robust kernel)")
    q.add_argument("--methods", default="batch,ekf,rts", help="comma-separated methods (batch, online, ekf, rts)")
    q.add_argument("-q", "--quiet", action="store_true", help="no progress bars")


def parse_override(text: str):
    """``KEY=VALUE`` (VALUE parsed as YAML) -> ``(key, value)``, for ``fgnav montecarlo --set``."""
    import argparse

    import yaml

    if "=" not in text:
        raise argparse.ArgumentTypeError(f"override {text!r}: expected KEY=VALUE, e.g. gnss_rate_hz=10")
    k, v = text.split("=", 1)
    return k.strip(), yaml.safe_load(v)
