"""What a campaign's counts say: exact confidence intervals, paired tests against the baseline.

Pure functions over the campaign's records (dicts as ``bench safety`` writes them).

* A rate ``k`` of ``n`` runs gets its Clopper-Pearson interval (exact, two-sided 95 %): zero
  failures in ``n`` runs bounds the per-run rate at ``1 - 0.025**(1/n)`` (about 3.7 / n), which
  is the number a zero is worth.
* Paired on the same encounters (the same seeded scenario at each alpha): McNemar's exact test on
  the discordant pairs (failed at one alpha only: under "no difference" each such pair is a fair
  coin, a binomial test), and the Wilcoxon signed-rank test on the closest-approach differences.
"""

from __future__ import annotations

import math

import numpy as np

CONFIDENCE = 0.95


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact two-sided interval of a binomial rate k/n; (nan, nan) for n = 0."""
    from scipy.stats import beta
    if n <= 0:
        return math.nan, math.nan
    if not 0 <= k <= n:
        raise ValueError(f"k must be in 0..n, got {k} of {n}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided p of McNemar's exact test: ``only_a`` pairs failed under A only, ``only_b`` under B
    only (concordant pairs carry no information).  1.0 without discordant pairs."""
    from scipy.stats import binomtest
    n = int(only_a) + int(only_b)
    if n == 0:
        return 1.0
    return float(binomtest(int(only_a), n, 0.5).pvalue)


def wilcoxon_paired(diffs) -> tuple[float | None, float | None]:
    """(median difference, two-sided p of the Wilcoxon signed-rank test) of paired differences;
    p None with fewer than 6 non-zero differences (the test cannot reach 5 % below that)."""
    from scipy.stats import wilcoxon
    d = np.asarray([x for x in diffs if x is not None and math.isfinite(x)], dtype=float)
    if d.size == 0:
        return None, None
    med = float(np.median(d))
    if np.count_nonzero(d) < 6:
        return med, None
    return med, float(wilcoxon(d, zero_method="wilcox").pvalue)


# --------------------------------------------------------------------------- outcomes of a run
OUTCOMES = (
    ("violation", "safety domain violated", lambda r: bool(r.get("collision"))),
    ("contact", "hull contact", lambda r: int(r.get("hull_contacts") or 0) > 0),
    ("grounding", "grounding", lambda r: int(r.get("groundings") or 0) > 0),
    ("not_arrived", "goal not reached", lambda r: not r.get("arrived")),
)


def any_failure(r: dict) -> bool:
    return bool(r.get("error")) or any(f(r) for _, _, f in OUTCOMES)


def rates(records: list[dict], confidence: float = CONFIDENCE) -> dict:
    """Per outcome (and ``failure``: any of them or an error): k, n, rate, (lo, hi)."""
    ok = [r for r in records if not r.get("error")]
    out = {}
    for name, _, f in OUTCOMES:
        k = sum(f(r) for r in ok)
        out[name] = {"k": k, "n": len(ok), "rate": k / len(ok) if ok else math.nan,
                     "ci": clopper_pearson(k, len(ok), confidence)}
    k = sum(any_failure(r) for r in records)
    out["failure"] = {"k": k, "n": len(records), "rate": k / len(records) if records else math.nan,
                      "ci": clopper_pearson(k, len(records), confidence)}
    return out


def pair_key(r: dict) -> tuple:
    return (r.get("encounter") or r["key"].split("@", 1)[0], int(r.get("repeat") or 0))


def paired(records: list[dict], alpha: float, baseline: float) -> dict | None:
    """The runs at ``alpha`` beside the baseline's on the same encounters: McNemar on failures and
    on violations, Wilcoxon on the closest approach (domain distance) differences."""
    at = lambda a: {pair_key(r): r for r in records if abs(r["alpha"] - a) < 1e-9 and not r.get("error")}
    ra, rb = at(alpha), at(baseline)
    keys = sorted(set(ra) & set(rb))
    if not keys:
        return None
    out = {"pairs": len(keys)}
    for name, test in (("failure", any_failure), ("violation", lambda r: bool(r.get("collision")))):
        only_a = sum(test(ra[k]) and not test(rb[k]) for k in keys)
        only_b = sum(test(rb[k]) and not test(ra[k]) for k in keys)
        out[name] = {"only_alpha": only_a, "only_baseline": only_b, "p": mcnemar_exact(only_a, only_b)}
    diffs = [ra[k]["min_domain_m"] - rb[k]["min_domain_m"] for k in keys
             if ra[k].get("min_domain_m") is not None and rb[k].get("min_domain_m") is not None]
    med, p = wilcoxon_paired(diffs)
    out["domain_diff"] = {"n": len(diffs), "median_m": med, "p": p,
                          "higher": sum(d > 0 for d in diffs), "lower": sum(d < 0 for d in diffs)}
    return out


def fmt_rate(x: dict) -> str:
    """``k/n (lo-hi %)``; the upper bound only for k = 0 (the interval's lower end is 0)."""
    lo, hi = x["ci"]
    if x["n"] == 0:
        return "-"
    if x["k"] == 0:
        return f"0/{x['n']} (< {_pct(hi)})"
    return f"{x['k']}/{x['n']} ({_pct(lo)}-{_pct(hi)})"


def _pct(x: float) -> str:
    if not math.isfinite(x):
        return "-"
    p = 100.0 * x
    return f"{p:.2g} %" if p < 1 else f"{p:.1f} %"


def fmt_p(p: float | None) -> str:
    if p is None:
        return "-"
    return "< 0.001" if p < 1e-3 else f"{p:.3f}"


def runs_for_bound(rate: float, confidence: float = CONFIDENCE) -> int:
    """Failure-free runs needed before the exact one-sided bound falls to ``rate``
    (two-sided interval's upper end: (1 - confidence) / 2 in the tail)."""
    tail = (1.0 - confidence) / 2.0
    return int(math.ceil(math.log(tail) / math.log(1.0 - rate)))


def markdown_section(records: list[dict], alphas, baseline: float, confidence: float = CONFIDENCE) -> list[str]:
    """The statistics section of the campaign table (Markdown lines)."""
    lab = lambda a: "1 (baseline)" if abs(a - baseline) < 1e-9 else f"{a:g}"
    c = f"{100 * confidence:g} %"
    lines = ["", f"## Rates with exact ({c} Clopper-Pearson) intervals", "",
             f"Each cell: runs with the outcome / runs ({c} interval; for none, its upper bound).  "
             f"Zero in n runs bounds the rate per run at about 3.7/n; below 1e-3 takes "
             f"{runs_for_bound(1e-3, confidence):,} failure-free runs, below 1e-4 {runs_for_bound(1e-4, confidence):,}.", "",
             "| alpha | " + " | ".join(t for _, t, _ in OUTCOMES) + " | any failure (or error) |",
             "|---|" + "---|" * (len(OUTCOMES) + 1)]
    for a in alphas:
        rs = [r for r in records if abs(r["alpha"] - a) < 1e-9]
        if not rs:
            continue
        x = rates(rs, confidence)
        lines.append(f"| {lab(a)} | " + " | ".join(fmt_rate(x[n]) for n, _, _ in OUTCOMES)
                     + f" | {fmt_rate(x['failure'])} |")
    templates = sorted({r["template"] for r in records})
    lines += ["", "Per template: domain violations / runs (interval), any failure / runs", "",
              "| template | " + " | ".join(f"alpha {lab(a)}" for a in alphas) + " |", "|---|" + "---|" * len(alphas)]
    for tpl in templates:
        cells = []
        for a in alphas:
            rs = [r for r in records if r["template"] == tpl and abs(r["alpha"] - a) < 1e-9]
            x = rates(rs, confidence)
            cells.append(f"{fmt_rate(x['violation'])}; {x['failure']['k']}/{x['failure']['n']}" if rs else "-")
        lines.append(f"| {tpl} | " + " | ".join(cells) + " |")
    tests = [(a, paired(records, a, baseline)) for a in alphas if abs(a - baseline) > 1e-9]
    tests = [(a, t) for a, t in tests if t]
    if tests:
        lines += ["", "## Paired with the baseline on the same encounters", "",
                  "McNemar's exact test on the discordant pairs (failed at one alpha only); Wilcoxon signed-rank "
                  "test on the closest-approach (domain distance) differences, risk-aware minus baseline.", "",
                  "| alpha | pairs | failed at this alpha only / at the baseline only (McNemar p) "
                  "| violated at this alpha only / at the baseline only (p) | domain distance difference: median, "
                  "higher / lower, Wilcoxon p |", "|---|---|---|---|---|"]
        for a, t in tests:
            d = t["domain_diff"]
            med = "-" if d["median_m"] is None else f"{d['median_m']:+.1f} m"
            lines.append(f"| {a:g} | {t['pairs']} | {t['failure']['only_alpha']} / {t['failure']['only_baseline']} "
                         f"({fmt_p(t['failure']['p'])}) | {t['violation']['only_alpha']} / "
                         f"{t['violation']['only_baseline']} ({fmt_p(t['violation']['p'])}) | {med}, "
                         f"{d['higher']} / {d['lower']}, {fmt_p(d['p'])} |")
        lines += ["", "Per template, paired: violations at this alpha only / at the baseline only (McNemar p); "
                  "median domain distance difference (Wilcoxon p)", "",
                  "| template | " + " | ".join(f"alpha {a:g}" for a, _ in tests) + " |", "|---|" + "---|" * len(tests)]
        for tpl in templates:
            sub = [r for r in records if r["template"] == tpl]
            cells = []
            for a, _ in tests:
                t = paired(sub, a, baseline)
                if t is None:
                    cells.append("-")
                    continue
                d = t["domain_diff"]
                med = "-" if d["median_m"] is None else f"{d['median_m']:+.1f} m"
                cells.append(f"{t['violation']['only_alpha']} / {t['violation']['only_baseline']} "
                             f"({fmt_p(t['violation']['p'])}); {med} ({fmt_p(d['p'])})")
            lines.append(f"| {tpl} | " + " | ".join(cells) + " |")
    return lines


def projection_lines(records: list[dict], arms: int, workers_here: int, encounters: int = 10_000,
                     machines=(1, 4, 16, 64), cores_per_machine: int = 16) -> list[str]:
    """Wall time of a campaign of ``encounters`` x ``arms`` runs from this campaign's measured cost
    per run (the mean of its runs' wall time on one worker), here and on N machines: runs are
    independent tasks, so the engine's throughput is workers / cost while the scheduler keeps up
    (a task is seconds of CPU, the scheduler's work per task milliseconds)."""
    walls = [float(r["wall_s"]) for r in records if r.get("wall_s") and not r.get("error")]
    if not walls:
        return []
    cost = float(np.mean(walls))
    runs = encounters * arms
    h = lambda workers: runs * cost / workers / 3600.0
    lines = ["", "## Projection", "",
             f"Measured cost per run: {cost:.1f} s of wall time on one worker (mean of {len(walls)} runs; median "
             f"{float(np.median(walls)):.1f} s), on this machine as loaded while it ran.  {encounters:,} encounters x "
             f"{arms} arms = {runs:,} runs: {h(workers_here):.1f} h here ({workers_here} workers), "
             + ", ".join(f"{h(n * cores_per_machine):.2f} h on {n} machine{'s' if n > 1 else ''} of "
                         f"{cores_per_machine} cores" for n in machines) + "."]
    cpus = [float(r["cpu_s"]) for r in records if r.get("cpu_s") and not r.get("error")]
    if cpus:
        c = float(np.mean(cpus))
        hc = lambda workers: runs * c / workers / 3600.0
        lines += ["", f"On cores of its own a run costs its CPU time: {c:.1f} s (mean of {len(cpus)} runs): "
                  f"{hc(workers_here):.1f} h here, " + ", ".join(
                      f"{hc(n * cores_per_machine):.2f} h on {n} machine{'s' if n > 1 else ''} of "
                      f"{cores_per_machine} cores" for n in machines) + "."]
    return lines
