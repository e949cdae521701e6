"""Refit the cheap tier's mapping to the FE sweep and report its errors.

Run: python docs/fit_mapping.py docs/fe_sweep.csv docs/fe_sweep_holdout.csv
(both CSVs are `metagen bench fe-sweep`'s; the second, drawn with another seed, is held out).
Prints the exponents to paste into metagen/model/params.py's MAPPING_LAWS and the errors
for MAPPING_ERROR.
"""

import csv
import sys

from metagen.search.mapping_fit import fit


def rows(path: str) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def main(fit_path: str, holdout_path: str) -> None:
    res = fit(rows(fit_path), rows(holdout_path))
    heads = ("before", "fit", "LOO", "held out", "before, held")
    print(f"{'constant':<8} {'exponents':<52} " + " ".join(f"{h:>14}" for h in heads))
    for name, r in res.items():
        ex = ", ".join(f"{x} {b:.4g}" for x, b in r["exponents"].items())
        keys = ("unfitted", "fit", "leave_one_out", "held_out", "held_out_unfitted")
        cols = [r.get(f"{k}_error") for k in keys]
        txt = [f"{e['median']:.1%} / {e['max']:.0%}" if e else "-" for e in cols]
        print(f"{name:<8} {ex:<52} " + " ".join(f"{t:>14}" for t in txt))
    print("(median / worst error as a factor - 1 against the fe-anchored constants; 'before' is")
    print(" the rule of thumb the fit replaced)")
    print(
        "MAPPING_LAWS =",
        {n: {x: round(b, 4) for x, b in r["exponents"].items()} for n, r in res.items()},
    )
    print(
        "MAPPING_ERROR =",
        {
            n: {
                k: (round(v, 3) if isinstance(v, float) else v)
                for k, v in r["held_out_error"].items()
            }
            for n, r in res.items()
            if "held_out_error" in r
        },
    )


if __name__ == "__main__":
    main(*sys.argv[1:3])
