#!/usr/bin/env python3
"""Forge a "foreign" rig log for `ehactl replay --csv` (tests/replay_csv.rs).

Input, one of:
  --from SI.csv      a measurement log in SI with the header `t_s,y_m,p_l_pa,v_e_v,u_v` (one
                     row per sample; the test writes it from a `sim closed-loop` run);
  --simulate SECONDS a run of this script's own simple rig: a second-order valve driving a
                     piston against a spring load, under a proportional position controller
                     moving 0 -> 20 mm in 1 s (not ehactl's model nor its controller).
Output: the run as another system would log it -- its own column names and order, its own
units (ms, mm, bar, mV), an extra column we do not read -- optionally with bad rows
injected.

Column mapping for the output (the `--columns` to replay it):
    time=time_ms:ms,position=pos_mm:mm,pressure=p_load_bar:bar,spool=spool_mV:mV,
    command=valve_cmd_mV:mV
and, from --simulate only, the controller's reference in a last column: reference=ref_mm:mm

Injections (ROW is a 0-based data row of the input; its line in the output is ROW + 2,
the header being line 1; a gap shifts the lines after it):
    --nan ROW[:COLUMN]     write NaN into a field (default column pos_mm)
    --empty ROW[:COLUMN]   leave a field empty
    --garbage ROW[:COLUMN] write a word that is no number
    --blank ROW            write a blank line instead of the row
    --time-back ROW        the row's time half a period before the previous row's
    --gap ROW:COUNT        leave out COUNT rows from ROW on
    --drop-column NAME     leave a column out of the file

Standard library only.
"""

import argparse
import csv
import math
import sys

HEADER = ["valve_cmd_mV", "time_ms", "temp_C", "pos_mm", "spool_mV", "p_load_bar"]


def row_col(spec, default="pos_mm"):
    row, _, col = spec.partition(":")
    return int(row), (col or default)


def simulate(seconds, period_s=1e-3, substeps=50):
    """Rows in SI of the script's own rig, explicit Euler at period_s / substeps."""
    m, area, v0, beta, kq = 440.0, 0.01, 0.004, 1e9, 6e-7
    ke, wv, zv, ps, b, k_load = 0.49, 152.0, 0.92, 1e7, 3000.0, 2e5
    kp, u_max = 100.0, 10.0
    y = yd = p = ve = ved = 0.0
    h = period_s / substeps
    rows = []
    for k in range(int(round(seconds / period_s)) + 1):
        t = k * period_s
        r = 0.02 * (0.5 - 0.5 * math.cos(math.pi * t)) if t < 1.0 else 0.02
        u = max(-u_max, min(u_max, kp * (r - y)))
        rows.append({"t_s": t, "y_m": y, "p_l_pa": p, "v_e_v": ve, "u_v": u, "r_m": r})
        for _ in range(substeps):
            q = kq * ve * math.sqrt(max(ps - math.copysign(1.0, ve) * p, 0.0))
            ydd = (area * p - b * yd - k_load * y) / m
            pd = 2.0 * beta / v0 * (q - area * yd)
            vedd = wv * wv * (ke * u - ve) - 2.0 * zv * wv * ved
            y, yd, p, ve, ved = y + h * yd, yd + h * ydd, p + h * pd, ve + h * ved, ved + h * vedd
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--from", dest="src", help="SI log t_s,y_m,p_l_pa,v_e_v,u_v")
    src.add_argument("--simulate", type=float, metavar="SECONDS", help="this script's own rig")
    ap.add_argument("--out", required=True)
    ap.add_argument("--nan", action="append", default=[])
    ap.add_argument("--empty", action="append", default=[])
    ap.add_argument("--garbage", action="append", default=[])
    ap.add_argument("--blank", action="append", type=int, default=[])
    ap.add_argument("--time-back", action="append", type=int, default=[])
    ap.add_argument("--gap", action="append", default=[])
    ap.add_argument("--drop-column", action="append", default=[])
    a = ap.parse_args()

    if a.src:
        with open(a.src, newline="") as f:
            rows = list(csv.DictReader(f))
    else:
        rows = simulate(a.simulate)
    out_rows = []
    prev_ms = None
    for r in rows:
        t_ms = float(r["t_s"]) * 1000.0
        out_rows.append({
            "valve_cmd_mV": repr(float(r["u_v"]) * 1000.0),
            "time_ms": repr(t_ms),
            "temp_C": "40.5",
            "pos_mm": repr(float(r["y_m"]) * 1000.0),
            "spool_mV": repr(float(r["v_e_v"]) * 1000.0),
            "p_load_bar": repr(float(r["p_l_pa"]) / 1e5),
            "ref_mm": repr(float(r.get("r_m", "nan")) * 1000.0),
        })
    period_ms = float(out_rows[1]["time_ms"]) - float(out_rows[0]["time_ms"])

    for spec in a.nan:
        i, c = row_col(spec)
        out_rows[i][c] = "NaN"
    for spec in a.empty:
        i, c = row_col(spec)
        out_rows[i][c] = ""
    for spec in a.garbage:
        i, c = row_col(spec)
        out_rows[i][c] = "n.a.v"
    for i in a.time_back:
        out_rows[i]["time_ms"] = repr(float(out_rows[i - 1]["time_ms"]) - 0.5 * period_ms)
    blank = set(a.blank)
    drop = set()
    for spec in a.gap:
        i, _, n = spec.partition(":")
        drop.update(range(int(i), int(i) + int(n)))
    header = HEADER + (["ref_mm"] if "r_m" in rows[0] else [])
    header = [h for h in header if h not in a.drop_column]

    with open(a.out, "w", newline="") as f:
        f.write(",".join(header) + "\n")
        for i, r in enumerate(out_rows):
            if i in drop:
                continue
            if i in blank:
                f.write("\n")
                continue
            f.write(",".join(r[h] for h in header) + "\n")
    print(f"wrote {len(out_rows) - len(drop)} rows to {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
