"""python3 -m dse.export_onnx IN --out OUT.onnx: a policy file as an ONNX graph (dse.export_onnx,
docs/onnx.md). Its own module, so that running it does not import it twice (dse imports
dse.onnx_export)."""

import argparse
import sys
import types

from ._dse import ComposedPolicy, DitPolicy, Error, ParseError, Policy
from .onnx_export import KINDS, export_onnx
from .torch_interop import import_torch


def load(path):
    """The policy of a file: .composed (dse.ComposedPolicy), .npz (dse.import_torch) or a policy
    file (.dsepol, dse.Policy). A DiT policy file is read, to be refused by the exporter by name."""
    if path.endswith(".composed"):
        return ComposedPolicy.load(path)
    if path.endswith(".npz"):
        return import_torch(path)
    try:
        return Policy.load(path)
    except ParseError:
        try:
            return DitPolicy.load(path)
        except Error:
            pass
        raise


def main(argv=None):
    """python3 -m dse.export_onnx IN --out OUT.onnx [--kind sampler|network] [--inference-steps K]
    [--clip C] [--batch B]: a policy (.dsepol, or a dse.torch_modules .npz) or a composed policy
    (.composed) as an ONNX graph: the whole sampler unrolled, start configurations and noise to
    joint trajectories (the default), or the network's noise prediction."""
    parser = argparse.ArgumentParser(prog="python3 -m dse.export_onnx",
                                     description=main.__doc__.split(":", 1)[1].strip())
    parser.add_argument("path", help="a policy file (.dsepol), a policy .npz (dse.export_torch) or a composed policy "
                        "(.composed)")
    parser.add_argument("--out", required=True, help="the .onnx file to write (atomically)")
    parser.add_argument("--kind", choices=KINDS, default="sampler",
                        help="sampler: the whole sampling loop unrolled (default); network: eps(x_t, t, observation)")
    parser.add_argument("--inference-steps", type=int, default=10,
                        help="sampler: DDIM (eta 0) over that many trailing steps, 0 for DDPM over every training "
                        "step (default 10, as Policy.sample)")
    parser.add_argument("--clip", type=float, default=4.0,
                        help="sampler: x0 clipped to +-CLIP in model units, 0 for off (default 4, as Policy.sample)")
    parser.add_argument("--batch", type=int, help="a fixed batch size (default: dynamic)")
    args = parser.parse_args(argv)
    try:
        policy = load(args.path)
        model = export_onnx(policy, args.out, args.kind, inference_steps=args.inference_steps, clip=args.clip,
                            batch=args.batch)
    except (Error, ImportError) as e:
        print(f"dse.export_onnx: {e}", file=sys.stderr)
        return 1
    inputs = ", ".join(f"{i.name} {_shape(i)}" for i in model.graph.input)
    outputs = ", ".join(f"{o.name} {_shape(o)}" for o in model.graph.output)
    print(f"{args.out}: {model.doc_string}; inputs {inputs}; outputs {outputs}; {len(model.graph.node)} nodes, "
          f"opset {model.opset_import[0].version}")
    return 0


def _shape(value_info):
    dims = value_info.type.tensor_type.shape.dim
    return "(" + ", ".join(d.dim_param or str(d.dim_value) for d in dims) + ")"


class _CallableModule(types.ModuleType):
    """`import dse.export_onnx` binds this module to the attribute dse.export_onnx, which is the
    function: the module calls it, so dse.export_onnx(policy, path, ...) works either way."""

    def __call__(self, *args, **kwargs):
        return export_onnx(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule

if __name__ == "__main__":
    raise SystemExit(main())
