"""S11: dilution of precision from the graph's marginal covariances, pseudoranges with and without pseudolites.

    .venv/bin/python tools/ranging/s11_dop.py
"""
from fgnav.dop import S11_PSEUDOLITES, S11_SATELLITES, dop_case


def main():
    print(f"satellites (az, el deg): {S11_SATELLITES}; pseudolites (e, n, u m): {S11_PSEUDOLITES}")
    print(f"{'case':32s} {'':9s} {'HDOP':>7s} {'VDOP':>7s} {'PDOP':>7s} {'TDOP':>7s} {'GDOP':>7s}")
    for pl in (False, True):
        r = dop_case(with_pseudolites=pl)
        name = f"{r['transmitters']} transmitters" + (" (6 sat + 3 pseudolites)" if pl else " (satellites only)")
        for src in ("graph", "geometry"):
            d = r[src]
            print(f"{name:32s} {src:9s} {d['hdop']:7.3f} {d['vdop']:7.3f} {d['pdop']:7.3f} {d['tdop']:7.3f} {d['gdop']:7.3f}")


if __name__ == "__main__":
    main()
