"""Decoders with and without the ordering term on one dataset, side by side: held-input usability and the
two-stroke human's final error (the rule of docs/results/ordered_latent).

    python benchmarks/ordered_latent.py --env opening --run runs/opening_s0 --out docs/results/ordered_latent/opening_s0

Trains, on RUN/datasets/ours.h5 with RUN/config.json's autoencoder settings, one decoder per setting of
``--settings`` (WEIGHT:HORIZON; 0:0 is the run's own, unordered) and writes each decoder, its usability
(``ula.usability.measure``) and its evaluation (``ula.pipeline.evaluate_decoder`` with RUN/config.json's eval) to
OUT, then prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from ula import data, envs, latent, pipeline, usability
from ula.config import RunConfig
from ula.envs import registry
from ula.files import write_json_atomic
from ula.processes import available_cores
from ula.settings import parse


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True)
    parser.add_argument("--run", type=Path, required=True, help="a `ula run` folder (its dataset and config)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--settings", nargs="+", default=["0:0", "1:20", "1:100"], help="WEIGHT:HORIZON")
    parser.add_argument("--no-eval", action="store_true", help="usability only")
    args = parser.parse_args()
    config = parse(RunConfig, RunConfig(), json.loads((args.run / "config.json").read_text()), what="config.json")
    dataset = data.Dataset.load(args.run / "datasets" / "ours.h5")
    task = registry.task(args.env)
    rows = []
    for setting in args.settings:
        weight, horizon = (float(x) for x in setting.split(":"))
        name = "unordered" if weight == 0 else f"w{weight:g}_h{horizon:g}"
        cfg = dataclasses.replace(config.latent, latent_dim=task.latent_dim, order_weight=weight,
                                  order_horizon=max(1, int(horizon)))
        start = time.time()
        decoder, stats = latent.train(dataset, cfg, task.qd_limit)
        path = decoder.save(args.out / f"{name}.pt")
        trained = time.time() - start
        use = usability.measure(args.env, latent.Decoder.load(path, env_id=envs.env_id(args.env)))
        row = {"setting": name, "order_weight": weight, "order_horizon": cfg.order_horizon,
               "train_loss": stats["train_loss"], "train_s": round(trained, 1), "usability": use.to_dict()}
        if not args.no_eval:
            result = pipeline.evaluate_decoder(args.env, path, config.eval, label=f"eval {name}",
                                               workers=available_cores(), progress=False)
            row["eval"] = {k: result[k] for k in ("mean_final_error", "std_final_error", "mean_closest_error", "n")}
            row["eval"]["final_error"] = result["final_error"]
        write_json_atomic(args.out / f"{name}.json", row)
        rows.append(row)
    show = task.show
    print(f"{'setting':<14}{'loss':>8}{'consistent':>12}{'scaling':>9}{'reversible':>12}  assignment / final error")
    for r in rows:
        u = r["usability"]
        err = show(r["eval"]["mean_final_error"]) if "eval" in r else "-"
        print(f"{r['setting']:<14}{r['train_loss']:>8.3f}{u['consistent']:>12.0%}{u['scaling']:>9.0%}"
              f"{u['reversible']:>12.0%}  {u['assignment']} / {err}")


if __name__ == "__main__":
    main()
