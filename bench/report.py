"""Joins bench_ours' and peers.py's JSON into one Markdown table of ratios, and draws the scaling
figure. Usage: report.py OURS.json PEERS.json META.json [FIGURE.svg]"""
import json
import sys


def fmt(s):
    if s is None:
        return "—"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.1f} ms"
    if s >= 1e-6:
        return f"{s * 1e6:.1f} µs"
    return f"{s * 1e9:.0f} ns"


def em_flops(n, d, k=20):
    """Flops of one textbook full-covariance EM iteration: per point and component, the
    difference (d), triangular solve (d²), squared norm (2d), the mean accumulation (2d) and the
    lower-triangle outer product (d(d+1)); exp and per-component work not counted."""
    return n * k * (d * d + d * (d + 1) + 6 * d)


def main():
    ours = json.load(open(sys.argv[1]))
    peers = json.load(open(sys.argv[2]))
    meta = json.load(open(sys.argv[3]))
    fig = sys.argv[4] if len(sys.argv) > 4 else None
    peak = meta.get("peak_gflops")
    rows = []

    def row(what, size, o, p, peer):
        ratio = f"{p / o:.1f}×" if (o and p) else "—"
        rows.append(f"| {what} | {size} | {fmt(o)} | {peer} | {fmt(p)} | {ratio} |")

    sk = {(r["n"], r["d"]): r for r in peers.get("sklearn_em", [])}
    gm = {(r["n"], r["d"]): r for r in peers.get("gmr_em", [])}
    flop_notes = []
    for e in ours["em"]:
        key = (e["n"], e["d"])
        size = f"N={e['n']}, D={e['d']}, K=20"
        s = sk.get(key)
        row("EM iteration (full cov.)", size, e["iter_s"], s and s["iter_s"],
            "scikit-learn GaussianMixture")
        g = gm.get(key)
        if g:
            row("EM iteration (full cov.)", size, e["iter_s"], g["iter_s"], "gmr GMM.from_samples")
        gf = em_flops(e["n"], e["d"]) / e["iter_s"] / 1e9
        pct = f", {100 * gf / peak:.1f} % of peak" if peak else ""
        flop_notes.append(f"N={e['n']}, D={e['d']}: {gf:.2f} GFLOP/s{pct}")
    for e in ours["em"]:
        s = sk.get((e["n"], e["d"]))
        row("fit(max_iter=1): E+M+final E", f"N={e['n']}, D={e['d']}", e["fit1_s"],
            s and s["fit1_s"], "scikit-learn GaussianMixture")
    gq = peers.get("gmr_query", {})
    row("GMR query, phase → 6 outputs", "K=20, one query", ours["gmr"]["query_s"],
        gq.get("single_s"), "gmr GMM.predict (1 row)")
    row("GMR query, phase → 6 outputs", "K=20, per query of 1 000", ours["gmr"]["query_s"],
        gq.get("batch_per_query_s"), "gmr GMM.predict (1 000 rows)")
    dm = peers.get("dmp", {})
    row("DMP step (ours: rhythmic, GMR forcing)", "3 DOF, dt=1 ms", ours["dmp"]["step_s"],
        dm.get("euler_cython_step_s"), "movement_primitives DMP, euler-cython")
    row("DMP step (ours: rhythmic, GMR forcing)", "3 DOF, dt=1 ms", ours["dmp"]["step_s"],
        dm.get("rk4_cython_step_s"), "movement_primitives DMP, rk4-cython (default)")
    dt = {r["n"]: r for r in peers.get("dtw", [])}
    for r in ours["dtw"]:
        p = dt.get(r["n"], {})
        row("DTW distance", f"{r['n']} × {r['n']}, 3-D", r["distance_s"], p.get("distance_s"),
            "dtaidistance distance_fast (C)")
    for r in ours["dtw"]:
        p = dt.get(r["n"], {})
        row("DTW with path", f"{r['n']} × {r['n']}, 3-D", r["path_s"], p.get("path_s"),
            "dtaidistance warping_path_fast (C)")
        row("DTW with path, fresh workspace", f"{r['n']} × {r['n']}, 3-D", r["path_fresh_s"],
            p.get("path_s"), "dtaidistance warping_path_fast (C)")
    L = ours["learn"]
    row("whole default `learn` (parse + learn)", f"4 takes × 15 s at 1 kHz ({L['rows']} rows)",
        L["parse_learn_s"], None, "no peer")

    print("| operation | size | Reprise | peer | peer time | peer / Reprise |")
    print("|---|---|---:|---|---:|---:|")
    print("\n".join(rows))
    print()
    print("EM effective rate (textbook flop count / our time): " + "; ".join(flop_notes))
    if peak:
        print(f"Peak FP64 of one core assumed: {peak:.0f} GFLOP/s ({meta.get('peak_note', '')})")
    print()
    print("Peak heap bytes per EM fit (counting allocator; fit_from / fit from k-means):")
    for e in ours["em"]:
        print(f"  N={e['n']:6d} D={e['d']}: {e['peak_bytes_fit_from'] / 1e6:7.2f} MB / "
              f"{e['peak_bytes_fit'] / 1e6:7.2f} MB  ({e['peak_bytes_fit'] / e['n']:.0f} B per point)")
    print(f"  learn (4 takes): {L['peak_bytes'] / 1e6:.1f} MB")
    chk = []
    for r in ours["dtw"]:
        p = dt.get(r["n"])
        if p:
            chk.append(f"n={r['n']}: ours {r['distance_sq']:.6g}, dtaidistance² "
                       f"{p['distance'] ** 2:.6g}, path {r['path_len']} vs {p['path_len']}")
    print("DTW agreement (sum of squared distances along the path): " + "; ".join(chk))

    if fig:
        draw(ours, peers, fig)


def draw(ours, peers, path):
    import matplotlib
    matplotlib.use("svg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for d, mk in [(3, "o"), (7, "s")]:
        e = [r for r in ours["em"] if r["d"] == d]
        ax[0].loglog([r["n"] for r in e], [r["iter_s"] * 1e3 for r in e], mk + "-",
                     label=f"Reprise D={d}")
        s = [r for r in peers.get("sklearn_em", []) if r["d"] == d]
        ax[0].loglog([r["n"] for r in s], [r["iter_s"] * 1e3 for r in s], mk + "--",
                     label=f"scikit-learn D={d}")
        g = [r for r in peers.get("gmr_em", []) if r["d"] == d]
        if g:
            ax[0].loglog([r["n"] for r in g], [r["iter_s"] * 1e3 for r in g], mk + ":",
                         label=f"gmr D={d}")
        ax[2].plot([r["n"] for r in e], [r["peak_bytes_fit"] / 1e6 for r in e], mk + "-",
                   label=f"Reprise fit, D={d}")
    ax[0].set(xlabel="N points", ylabel="ms per EM iteration (K=20)", title="EM iteration")
    ax[0].legend(fontsize=7)
    n = [r["n"] for r in ours["dtw"]]
    ax[1].loglog(n, [r["path_s"] * 1e3 for r in ours["dtw"]], "o-", label="Reprise, path")
    ax[1].loglog(n, [r["distance_s"] * 1e3 for r in ours["dtw"]], "o:", label="Reprise, distance")
    pd = peers.get("dtw", [])
    ax[1].loglog([r["n"] for r in pd], [r["path_s"] * 1e3 for r in pd], "s-",
                 label="dtaidistance, path")
    ax[1].loglog([r["n"] for r in pd], [r["distance_s"] * 1e3 for r in pd], "s:",
                 label="dtaidistance, distance")
    ax[1].set(xlabel="samples per series (n × n cells)", ylabel="ms", title="DTW, 3-D")
    ax[1].legend(fontsize=7)
    ax[2].set(xlabel="N points", ylabel="peak heap MB", title="Memory of one EM fit (K=20)")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
