"""``python -m jaxcal.bench predictor``: latency of a loaded predictor
(``jaxcal.load_predictor``), one touch and a batch of 1,000, for M1, M2 and M3 trained on the real
NICO 2-s rows; float32 (as a controller runs it). Beside it, the same models called without
``jax.jit`` (Equinox's eager call) and the host-checked predictor (``checked=True``), in the
same run. The latencies do not depend on how long the models trained: ``--quick`` trains 2
epochs."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import jax
import numpy as np

from jaxcal.bench._common import add_real_data_robot, check_real_data_robot, emit, timeit
from jaxcal.models.io import load_predictor, save_model
from jaxcal.models.train import TrainConfig
from jaxcal.paths import nico_dataset
from jaxcal.runs.training import train_model, training_data


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m jaxcal.bench predictor")
    ap.add_argument(
        "--quick", action="store_true", help="M2/M3 trained 2 epochs (a smoke run: same shapes)"
    )
    add_real_data_robot(ap)
    args = ap.parse_args(argv)
    check_real_data_robot(ap, args.robot)
    cfg = TrainConfig(epochs=2) if args.quick else None
    data = training_data(nico_dataset() / "model1" / "2seconds")
    one = np.array([960.0, 540.0], np.float32)
    batch = np.random.default_rng(0).uniform([100, 100], [1800, 1000], (1000, 2)).astype(np.float32)
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("m1", "m2", "m3"):
            model, _ = train_model(kind, data, cv=False, config=cfg)
            path = save_model(Path(tmp) / f"{kind}.eqx", model, domain=data.domain)
            predict = load_predictor(path)
            checked = load_predictor(path, checked=True)
            inside = batch[np.asarray(predict.domain.contains(batch))]
            eager = predict.model
            figures[kind] = {
                "jit_one_us": timeit(lambda p=predict: p(one).block_until_ready()) * 1e6,
                "jit_batch1000_us": timeit(lambda p=predict: p(batch).block_until_ready()) * 1e6,
                "eager_one_us": timeit(lambda m=eager: jax.block_until_ready(m(one))) * 1e6,
                # the host-checked predictor (finite, on screen, in the calibrated area) on the
                # batch's pixels that lie inside the area (it raises on the others)
                "checked_one_us": timeit(lambda p=checked: p(one).block_until_ready()) * 1e6,
                "checked_batch_n": int(len(inside)),
                "checked_batch_us": timeit(lambda p=checked, x=inside: p(x).block_until_ready())
                * 1e6,
            }
            f = figures[kind]
            print(
                f"# {kind}: one touch {f['jit_one_us']:.1f} us, 1,000 touches "
                f"{f['jit_batch1000_us']:.1f} us (jit); eager one {f['eager_one_us']:.0f} us; "
                f"checked one {f['checked_one_us']:.0f} us, {f['checked_batch_n']} touches "
                f"{f['checked_batch_us']:.0f} us",
                flush=True,
            )
    emit("predictor", figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
