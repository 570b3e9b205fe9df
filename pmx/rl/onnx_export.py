"""``python -m pmx.rl.onnx_export RUN_DIR [--out FILE]``: the policy bundle as an ONNX model for
deployment, in the spirit of BeyondMimic's exported policies.

The graph maps ``obs`` (batch, obs_dim) float32 (the raw policy observation, laid out as
``policy.json``'s ``observation_layout``) to ``actions`` (batch, 29): observation normalisation
(``(obs - obs_mean) / obs_std``), the ELU MLP, the Gaussian mean. Joint targets are
``default_joint_pos + action_scale * actions``. The model's metadata holds, as comma-separated
strings: ``joint_names``, ``default_joint_pos``, ``action_scale``, ``joint_stiffness`` (Kp),
``joint_damping`` (Kd), ``effort_limit``, ``observation_names``; and ``ctrl_dt``, ``policy``,
``motion``, ``pmx_bundle_version``. Built with the ``onnx`` package from the bundle's numpy arrays;
the result is checked with ``onnx.checker``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pmx.rl.bundle import PolicyBundle, load_bundle

OPSET = 17


def _csv(values) -> str:
    return ",".join(f"{v:.9g}" if isinstance(v, float) else str(v) for v in values)


def metadata(bundle: PolicyBundle) -> dict[str, str]:
    m = bundle.meta
    out = {"joint_names": _csv(m["joint_names"]), "default_joint_pos": _csv(m["default_joint_pos"]),
           "action_scale": _csv(m["action_scale"]), "joint_stiffness": _csv(m["kp"]),
           "joint_damping": _csv(m["kd"]), "observation_names": _csv(m["observation_terms"]),
           "ctrl_dt": f"{m['ctrl_dt']:.9g}", "policy": str(m.get("policy", "")),
           "motion": str(m.get("motion", "")), "pmx_bundle_version": str(m.get("bundle_version", ""))}
    if "effort_limit" in m:
        out["effort_limit"] = _csv(m["effort_limit"])
    return out


def build_model(bundle: PolicyBundle):
    """The ONNX ModelProto of a bundle."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    obs_dim = int(bundle.obs_mean.shape[0])
    act_dim = int(bundle.layers[-1][1].shape[0])
    inits = [numpy_helper.from_array(np.asarray(bundle.obs_mean, np.float32), "obs_mean"),
             numpy_helper.from_array(np.asarray(bundle.obs_std, np.float32), "obs_std")]
    nodes = [helper.make_node("Sub", ["obs", "obs_mean"], ["obs_centred"]),
             helper.make_node("Div", ["obs_centred", "obs_std"], ["x0"])]
    x = "x0"
    for i, (k, b) in enumerate(bundle.layers):
        inits += [numpy_helper.from_array(np.asarray(k, np.float32), f"layer{i}/kernel"),
                  numpy_helper.from_array(np.asarray(b, np.float32), f"layer{i}/bias")]
        last = i == len(bundle.layers) - 1
        lin = "actions" if last else f"layer{i}/linear"
        nodes.append(helper.make_node("Gemm", [x, f"layer{i}/kernel", f"layer{i}/bias"], [lin], name=f"layer{i}"))
        if not last:
            nodes.append(helper.make_node("Elu", [lin], [f"layer{i}/elu"], alpha=1.0))
            x = f"layer{i}/elu"
    graph = helper.make_graph(
        nodes, "pmx_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["batch", act_dim])],
        initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="pmx")
    model.ir_version = 8   # readable by onnxruntime >= 1.10 and by most deployment runtimes
    helper.set_model_props(model, metadata(bundle))
    onnx.checker.check_model(model)
    return model


def export_onnx(run_or_bundle, out: Path | None = None) -> Path:
    """Write ``policy.onnx`` (default: beside the bundle's files) and return its path."""
    import onnx

    bundle = run_or_bundle if isinstance(run_or_bundle, PolicyBundle) else load_bundle(Path(run_or_bundle))
    if out is None:
        if isinstance(run_or_bundle, PolicyBundle):
            raise ValueError("export_onnx of an in-memory bundle needs an output path")
        p = Path(run_or_bundle)
        out = (p / "policy" if (p / "policy" / "policy.json").is_file() else p) / "policy.onnx"
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.tmp")
    onnx.save(build_model(bundle), str(tmp))
    tmp.replace(out)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pmx.rl.onnx_export", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="run directory (or its policy/ folder)")
    p.add_argument("--out", help="ONNX file to write (default: RUN/policy/policy.onnx)")
    args = p.parse_args(argv)
    try:
        import onnx  # noqa: F401
    except ImportError:
        print("error: the onnx package is not installed (pip install onnx)", file=sys.stderr)
        return 2
    try:
        path = export_onnx(args.run, args.out)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
