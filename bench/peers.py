"""The Python references of the comparison harness, on the files `bench_data` wrote.

Times (median of repetitions, one thread: OMP/OPENBLAS/MKL_NUM_THREADS=1 from run.sh and
threadpoolctl's limit around everything) and prints one JSON object on stdout:

- scikit-learn GaussianMixture (covariance_type='full', K = 20), warm-started from the same
  model as ours (weights_init, means_init, precisions_init): per EM iteration as
  (t(fit, max_iter=11) - t(fit, max_iter=1)) / 10 with tol=0, as bench_ours does; also one
  direct `_e_step` + `_m_step` pair (private API) as a cross-check, and fit(max_iter=1).
- gmr GMM: EM per iteration the same way (from_samples with n_iter 1 and 6 from the same warm
  start), a single GMR query (predict on one row) and a batch of 1 000 rows.
- movement_primitives DMP (discrete, 3-D, 20 weights per dimension, dt = 1 ms): one step with
  the Cython Euler and the Cython RK4 integrators.
- dtaidistance (C): 3-D DTW distance (distance_fast) and with the path (warping_path_fast).
"""
import json
import os
import sys
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

QUICK = "BENCH_QUICK" in os.environ


def median_s(reps, f):
    t = []
    for _ in range(max(1, reps)):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    t.sort()
    return t[len(t) // 2]


def load(d, name, cols=None):
    a = np.fromfile(os.path.join(d, name), dtype="<f8")
    return a if cols is None else a.reshape(-1, cols)


def model(d, name):
    with open(os.path.join(d, name)) as f:
        m = json.load(f)
    k = len(m["weights"])
    dim = m["dim"]
    return (np.array(m["weights"]), np.array(m["means"]).reshape(k, dim),
            np.array(m["covs"]).reshape(k, dim, dim))


def bench_sklearn(d, man, out):
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture
    warnings.simplefilter("ignore", ConvergenceWarning)
    rows = []
    for e in man["em"]:
        n, dim = e["n"], e["d"]
        X = load(d, e["data"], dim)
        w, mu, cov = model(d, e["init"])
        prec = np.linalg.inv(cov)

        def gm(it):
            return GaussianMixture(n_components=20, covariance_type="full", max_iter=it,
                                   tol=0.0, reg_covar=1e-6, weights_init=w, means_init=mu,
                                   precisions_init=prec, init_params="random_from_data",
                                   random_state=0)
        reps = 3 if QUICK or n >= 64000 else 7
        t1 = median_s(reps, lambda: gm(1).fit(X))
        t11 = median_s(reps, lambda: gm(11).fit(X))
        g = gm(1).fit(X)

        def one():
            _, log_resp = g._e_step(X)
            g._m_step(X, log_resp)
        direct = median_s(reps, one)
        rows.append({"n": n, "d": dim, "iter_s": (t11 - t1) / 10, "fit1_s": t1,
                     "direct_iter_s": direct})
        print(f"sklearn n={n} d={dim}: {(t11 - t1) / 10 * 1e3:.1f} ms/iter "
              f"(direct {direct * 1e3:.1f})", file=sys.stderr)
    out["sklearn_em"] = rows


def bench_gmr(d, man, out):
    from gmr import GMM
    rows = []
    for e in man["em"]:
        n, dim = e["n"], e["d"]
        if n > 16000 and not os.environ.get("BENCH_GMR_LARGE"):
            continue  # minutes per point; BENCH_GMR_LARGE=1 includes it
        X = load(d, e["data"], dim)
        w, mu, cov = model(d, e["init"])

        def fit(it):
            GMM(20, priors=w.copy(), means=mu.copy(), covariances=cov.copy(),
                random_state=0).from_samples(X, R_diff=0.0, n_iter=it)
        reps = 1 if QUICK else 3
        t1 = median_s(reps, lambda: fit(1))
        t6 = median_s(reps, lambda: fit(6))
        rows.append({"n": n, "d": dim, "iter_s": (t6 - t1) / 5})
        print(f"gmr EM n={n} d={dim}: {(t6 - t1) / 5 * 1e3:.1f} ms/iter", file=sys.stderr)
    out["gmr_em"] = rows

    g = man["gmr"]
    w, mu, cov = model(d, g["model"])
    gm = GMM(20, priors=w, means=mu, covariances=cov, random_state=0)
    phases = load(d, g["phases"])
    idx = np.array([g["input"]])
    single = [phases[i:i + 1].reshape(1, 1) for i in range(0, 1000, 5)]

    def singles():
        for s in single:
            gm.predict(idx, s)
    t = median_s(5, singles) / len(single)
    batch = phases.reshape(-1, 1)
    tb = median_s(7, lambda: gm.predict(idx, batch)) / len(phases)
    first = gm.predict(idx, phases[500:501].reshape(1, 1))[0].tolist()
    out["gmr_query"] = {"single_s": t, "batch_per_query_s": tb, "at_phase_500": first}
    print(f"gmr query: {t * 1e6:.0f} us single, {tb * 1e6:.2f} us batched", file=sys.stderr)


def bench_dmp(d, man, out):
    from movement_primitives.dmp import DMP
    m = man["dmp"]
    Y = load(d, m["demo"], m["dim"])
    T = np.arange(len(Y)) * m["dt_s"]
    dmp = DMP(n_dims=3, execution_time=T[-1], dt=m["dt_s"], n_weights_per_dim=20)
    dmp.imitate(T, Y)
    dmp.configure(start_y=Y[0], goal_y=Y[-1])
    res = {}
    for fn in ["euler-cython", "rk4-cython"]:
        def run():
            dmp.reset()
            y, yd = Y[0].copy(), np.zeros(3)
            for _ in range(len(T) - 1):
                y, yd = dmp.step(y, yd, step_function=fn)
        res[fn.replace("-", "_") + "_step_s"] = median_s(5, run) / (len(T) - 1)
    out["dmp"] = res
    print(f"dmp step: {res}", file=sys.stderr)


def bench_dtw(d, man, out):
    from dtaidistance import dtw, dtw_ndim
    rows = []
    for p in man["dtw"]:
        n = p["n"]
        a = np.ascontiguousarray(load(d, p["a"], 3))
        b = np.ascontiguousarray(load(d, p["b"], 3))
        reps = 2 if QUICK or n >= 8000 else 5
        dist = dtw_ndim.distance_fast(a, b)
        td = median_s(reps, lambda: dtw_ndim.distance_fast(a, b))
        tp = median_s(reps, lambda: dtw.warping_path_fast(a, b, use_ndim=True,
                                                          include_distance=True))
        path, _ = dtw.warping_path_fast(a, b, use_ndim=True, include_distance=True)
        rows.append({"n": n, "distance_s": td, "path_s": tp, "distance": dist,
                     "path_len": len(path)})
        print(f"dtaidistance n={n}: {td * 1e3:.0f} ms, path {tp * 1e3:.0f} ms", file=sys.stderr)
    out["dtw"] = rows


def main():
    d = sys.argv[1] if len(sys.argv) > 1 else "bench/data"
    with open(os.path.join(d, "manifest.json")) as f:
        man = json.load(f)
    out = {"env": {k: os.environ.get(k) for k in
                   ["OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OMP_NUM_THREADS",
                    "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"]}}
    only = set(os.environ.get("BENCH_ONLY", "sklearn,gmr,dmp,dtw").split(","))
    with threadpool_limits(limits=1):
        out["threadpools"] = [{k: i.get(k) for k in
                               ["user_api", "internal_api", "num_threads", "version",
                                "architecture"]} for i in threadpool_info()]
        if "sklearn" in only:
            bench_sklearn(d, man, out)
        if "gmr" in only:
            bench_gmr(d, man, out)
        if "dmp" in only:
            bench_dmp(d, man, out)
        if "dtw" in only:
            bench_dtw(d, man, out)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
