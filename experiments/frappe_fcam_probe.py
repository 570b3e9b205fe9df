"""How much FRAPPE++'s features vary *within* a window, on a trained run's validation windows.

    python experiments/frappe_fcam_probe.py RUN_DIR DATA_ROOT [--val-fraction 0.2]

For each of the image TCAM output (h_rgb), the pressure TCAM output (h_p) and FCAM's attended part,
"spread" is the mean over windows of the std across a window's frames, divided by the std over all
frames (1: a window varies as much as the whole data; 0: one feature for the whole window). Also
printed: the within-window std of the predicted and of the true root-relative joints (mm). This is
the probe of experiments/results/frappe_ablation/diagnosis.md (time-blind FCAM: 0.005).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pmx.estimator import data as D  # noqa: E402
from pmx.estimator.infer import load_predictor  # noqa: E402
from pmx.estimator.model import FrappePP  # noqa: E402
from pmx.estimator.regressor import body_joints, decode  # noqa: E402


def spread(x) -> float:
    x = np.asarray(x)
    return float(x.std(axis=1).mean() / (x.reshape(-1, x.shape[-1]).std(0).mean() + 1e-9))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("data")
    p.add_argument("--val-fraction", type=float, default=0.2)
    args = p.parse_args(argv)
    pr = load_predictor(args.run)
    m = pr.cfg.model
    seqs = D.load_dataset(args.data, pr.cfg, progress=False)
    _, val = D.split_by_subject(seqs, args.val_fraction)
    win = D.make_windows([s.num_frames for s in val], m.window, m.window)
    batch = D.make_batch(val, win, pr.stats, m)
    theta, inter = FrappePP(m).apply(pr.params, batch["image"], batch.get("pressure"), batch["valid"],
                                     capture_intermediates=True)
    inter = inter["intermediates"]
    print(f"{args.run}: {len(win)} validation windows of {m.window} frames, ablation {m.ablation}")
    print(f"  h_rgb spread {spread(inter['image_temporal']['__call__'][0][0]):.3f}")
    if "pressure_temporal" in inter:
        print(f"  h_p   spread {spread(inter['pressure_temporal']['__call__'][0][0]):.3f}")
    if "fcam" in inter:
        f = inter["fcam"]["__call__"][0]
        print(f"  FCAM attended part spread {spread(f[..., :f.shape[-1] // 2]):.3f}")
    gt = np.asarray(batch["joints"] - batch["joints"][..., :1, :])
    pj = np.asarray(body_joints(decode(theta, pr._jstats)))
    pj = pj - pj[..., :1, :]
    print(f"  root-relative joints, within-window std: predicted {1e3 * pj.std(axis=1).mean():.1f} mm, "
          f"true {1e3 * gt.std(axis=1).mean():.1f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
