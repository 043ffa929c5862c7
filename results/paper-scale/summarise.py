"""The tables of results/paper-scale/README.md, from the merged runs tables of the three
studies (experiments/paper-scale/*.toml, run with `dembal run`). Every figure is the counted
parallel time (`counted_parallel_s`: the slowest rank's modelled cost per interval, plus the
modelled balancing cost), which is deterministic.

    python3 results/paper-scale/summarise.py            (needs polars)
"""
import math
import sys
from pathlib import Path

import polars as pl

HERE = Path(__file__).resolve().parent
T = "counted_parallel_s"
RANKS = [8, 16, 32, 64, 128]


def runs(study):
    return pl.read_parquet(HERE / study / "runs.parquet")


def fmt(x, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"


def table(header, rows):
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for r in rows:
        print("| " + " | ".join(str(c) for c in r) + " |")
    print()


def weights():
    df = runs("weights")
    pk = df.filter((pl.col("case") == "packing"))
    print("### Packing 1e5, frequent 100 Hz, sfc-morton: counted time over the column's best\n")
    alphas = sorted(pk.filter(pl.col("balance_weight") != "cost")["balance_alpha"].unique().to_list())
    cols = [(w, r) for w in ["linear", "quadratic"] for r in RANKS]
    best = {}
    for w, r in cols:
        sub = pk.filter((pl.col("balance_weight") == w) & (pl.col("balance_ranks") == r))
        best[(w, r)] = sub[T].min()
    rows = []
    for a in alphas:
        row = [fmt(a)]
        for w, r in cols:
            sub = pk.filter(
                (pl.col("balance_weight") == w)
                & (pl.col("balance_ranks") == r)
                & (pl.col("balance_alpha") == a)
            )
            v = sub[T].min() if sub.height else None
            mark = " **min**" if v is not None and v == best[(w, r)] else ""
            row.append((fmt(v / best[(w, r)], 4) if v is not None else "-") + mark)
        rows.append(row)
    crow = ["cost weight"]
    for w, r in cols:
        sub = pk.filter((pl.col("balance_weight") == "cost") & (pl.col("balance_ranks") == r))
        crow.append(fmt(sub[T].min() / best[(w, r)], 4) if sub.height else "-")
    rows.append(crow)
    table(["alpha/beta"] + [f"{w[:4]} R={r}" for w, r in cols], rows)
    print("Best counted time (s) per column: " + ", ".join(
        f"{w[:4]} R={r}: {fmt(best[(w, r)], 4)}" for w, r in cols) + "\n")

    sc = df.filter(pl.col("case") != "packing")
    print("### Drum, silo, V-blender, frequent: best alpha/beta and the cost weight\n")
    rows = []
    for case in ["drum", "silo", "vblender"]:
        for p in ["sfc-morton", "metis-kway"]:
            for r in [8, 64]:
                sub = sc.filter(
                    (pl.col("case") == case)
                    & (pl.col("balance_partitioner") == p)
                    & (pl.col("balance_ranks") == r)
                )
                if not sub.height:
                    continue
                row = [case, p, r]
                for w in ["linear", "quadratic"]:
                    s = sub.filter(pl.col("balance_weight") == w).sort(T)
                    row += [fmt(s["balance_alpha"][0]), fmt(s[T][0], 4)]
                c = sub.filter(pl.col("balance_weight") == "cost")
                bl = min(
                    sub.filter(pl.col("balance_weight") == w)[T].min()
                    for w in ["linear", "quadratic"]
                )
                worst = sub.filter(pl.col("balance_weight") != "cost")[T].max()
                row += [fmt(c[T][0], 4) if c.height else "-",
                        fmt(c[T][0] / bl, 4) if c.height else "-",
                        fmt(worst / bl, 4)]
                rows.append(row)
    table(["case", "partitioner", "ranks", "best linear alpha", "time (s)",
           "best quadratic alpha", "time (s)", "cost weight (s)", "cost / best",
           "worst alpha / best"], rows)


def frequency():
    df = runs("frequency")
    print("### Packing 1e5, frequent at 10-1000 Hz: counted time over the row's best "
          "(balancing share in brackets)\n")
    hz = sorted({round(1 / e) for e in df["balance_every"].to_list()})
    rows = []
    for p in df["balance_partitioner"].unique().sort().to_list():
        for r in RANKS:
            sub = df.filter((pl.col("balance_partitioner") == p) & (pl.col("balance_ranks") == r))
            if not sub.height:
                continue
            b = sub[T].min()
            row = [p, r]
            for f in hz:
                s = sub.filter((1 / pl.col("balance_every")).round(0) == f)
                v = s[T][0]
                share = s["counted_lb_s"][0] / v
                row.append(f"{fmt(v / b, 4)} ({share:.1%})" + (" **min**" if v == b else ""))
            rows.append(row)
    table(["partitioner", "ranks"] + [f"{f} Hz" for f in hz], rows)


def schemes():
    df = runs("schemes")
    schemes = ["none", "once", "frequent", "dynamic", "cost-aware"]
    for r in [64] + [x for x in RANKS if x != 64]:
        at = df.filter(pl.col("balance_ranks") == r)
        if not at.height:
            continue
        if r == 64:
            print("### Schemes at 64 ranks, linear weight 50: counted time (s), "
                  "rebalances in brackets, cost weight beside\n")
            rows = []
            for case in ["packing", "drum", "silo", "vblender"]:
                for p in at["balance_partitioner"].unique().sort().to_list():
                    sub = at.filter((pl.col("case") == case) & (pl.col("balance_partitioner") == p))
                    if not sub.height:
                        continue
                    row = [case, p]
                    none = None
                    best = math.inf
                    for w in ["linear", "cost"]:
                        for s in schemes:
                            if w == "cost" and s == "none":
                                continue
                            x = sub.filter((pl.col("balance_scheme") == s) & (pl.col("balance_weight") == w))
                            if not x.height:
                                row.append("-")
                                continue
                            v, n = x[T][0], x["lb_count"][0]
                            if s == "none":
                                none = v
                            else:
                                best = min(best, v)
                            row.append(f"{fmt(v, 4)} ({n})")
                    row.append(fmt(best / none, 3) if none else "-")
                    rows.append(row)
            table(["case", "partitioner"] + schemes + [f"{s} (cost)" for s in schemes[1:]]
                  + ["best / none"], rows)
    print("### Best balanced over none, per rank count (linear and cost weights, every scheme "
          "and partitioner; the partitioner of the best in brackets)\n")
    rows = []
    for case in ["packing", "drum", "silo", "vblender"]:
        row = [case]
        for r in RANKS:
            sub = df.filter((pl.col("case") == case) & (pl.col("balance_ranks") == r))
            if not sub.height:
                row.append("-")
                continue
            none = sub.filter(pl.col("balance_scheme") == "none")[T].min()
            bal = sub.filter(pl.col("balance_scheme") != "none").sort(T)
            row.append(f"{fmt(bal[T][0] / none, 3)} ({bal['balance_scheme'][0]}, "
                       f"{bal['balance_partitioner'][0]}, {bal['balance_weight'][0]})")
        rows.append(row)
    table(["case"] + [f"R={r}" for r in RANKS], rows)
    print("### Which scheme wins: counted time over the best scheme of the same case, "
          "partitioner, weight and rank count, averaged over partitioners and rank counts\n")
    rows = []
    for case in ["packing", "drum", "silo", "vblender"]:
        for w in ["linear", "cost"]:
            sub = df.filter((pl.col("case") == case) & (pl.col("balance_weight") == w))
            if not sub.height:
                continue
            best = sub.group_by(["balance_partitioner", "balance_ranks"]).agg(
                pl.col(T).min().alias("best"))
            j = sub.join(best, on=["balance_partitioner", "balance_ranks"])
            j = j.with_columns((pl.col(T) / pl.col("best")).alias("rel"))
            row = [case, w]
            for s in schemes:
                x = j.filter(pl.col("balance_scheme") == s)
                row.append(fmt(x["rel"].mean(), 4) if x.height else "-")
            rows.append(row)
    table(["case", "weight"] + schemes, rows)


if __name__ == "__main__":
    which = sys.argv[1:] or ["weights", "frequency", "schemes"]
    for w in which:
        if (HERE / w / "runs.parquet").exists():
            print(f"## {w}\n")
            globals()[w]()
