"""The ``acldss`` command."""

from __future__ import annotations

import argparse
import json
import signal
import sys

import numpy as np

from .knee.equilibrium import ConvergenceError
from .knee.geometry import bone_meshes, plateau_mesh
from .knee.model import acl_deficient, compile_model
from .knee.schema import DEFAULT_MODEL, ModelFileError, load_spec


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _model(args):
    model = compile_model(load_spec(args.model or DEFAULT_MODEL))
    return acl_deficient(model) if getattr(args, "acl_deficient", False) else model


def cmd_model_check(args) -> int:
    path = args.path or DEFAULT_MODEL
    spec = load_spec(path)
    model = compile_model(spec)
    print(f"{path}: valid ({spec.name}, {spec.side} knee, schema {spec.schema_version}, hash {model.content_hash})")
    print(f"tibia (shank + foot): {spec.tibia.mass_kg:.2f} kg, centre of mass {spec.tibia.com_mm} mm")
    print("\nbundles at the reference pose:")
    print(f"  {'name':8s} {'length mm':>10s} {'l0 mm':>8s} {'strain':>8s} {'k N':>8s}")
    b = model.bundles
    for i, name in enumerate(b.names):
        strain = b.reference_length[i] / b.zero_load_length[i] - 1
        print(f"  {name:8s} {b.reference_length[i] * 1e3:10.2f} {b.zero_load_length[i] * 1e3:8.2f} "
              f"{strain:8.3f} {b.stiffness[i]:8.0f}")
    print("\ncontact surfaces:")
    for comp in spec.contact.compartments:
        mesh = plateau_mesh(comp)
        sphere_area = 4 * np.pi * comp.condyle_radius_mm ** 2
        print(f"  {comp.name}: tibial plateau {mesh.area * 1e6:.0f} mm^2 in {len(mesh.faces)} faces; "
              f"femoral condyle sphere r = {comp.condyle_radius_mm:g} mm ({sphere_area:.0f} mm^2)")
    display = ", ".join(f"{name} {len(mesh.faces)} faces" for name, mesh in bone_meshes(spec).items())
    print(f"  display meshes: {display}")
    print("\nmuscles (activation):")
    for i, name in enumerate(model.muscles.names):
        print(f"  {name}: {model.muscles.fmax[i]:.0f} N max, activation {model.muscles.activation[i]:g}")
    return 0


def cmd_model_export_osim(args) -> int:
    from .opensim.export import export_osim

    written = export_osim(_model(args), args.out)
    print(f"wrote {written[0]} and {len(written) - 1} mesh files beside it")
    return 0


def cmd_model_import_osim(args) -> int:
    from .knee.schema import write_spec
    from .opensim.importer import OsimImportError, import_osim

    try:
        result = import_osim(args.path)
    except OsimImportError as err:
        for problem in err.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    write_spec(result.spec, args.out)
    print(f"wrote {args.out}: {len(result.spec.ligaments)} bundles, {len(result.spec.muscles)} muscles, "
          f"{len(result.spec.contact.compartments)} contact compartments")
    if result.not_imported:
        print("not imported as is:")
        for line in result.not_imported:
            print(f"  - {line}")
    return 0


def _print_table(points, key, key_label):
    names = list(points[0]["ligaments"])
    header = f"{key_label:>8s} {'ant mm':>7s} {'int deg':>8s} " + " ".join(f"{n:>13s}" for n in names)
    print(header)
    print(" " * 26 + " ".join(f"{'strain  N':>13s}" for _ in names))
    for p in points:
        cells = " ".join(f"{p['ligaments'][n]['strain']:6.3f} {p['ligaments'][n]['force_n']:6.1f}" for n in names)
        print(f"{p[key]:8.1f} {p['anterior_translation_mm']:7.2f} {p['internal_rotation_deg']:8.2f} {cells}")


def cmd_simulate_lachman(args) -> int:
    from .protocols.lachman import lachman

    result = lachman(_model(args), args.flexion, args.forces, args.solver)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"Lachman at {args.flexion:g} deg flexion, {args.solver} solver, {result['elapsed_s'] * 1e3:.1f} ms")
        _print_table(result["points"], "force_n", "force N")
    return 0


def cmd_simulate_flexion(args) -> int:
    from .protocols.flexion import passive_flexion

    result = passive_flexion(_model(args), args.start, args.stop, args.step)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"passive flexion {args.start:g} -> {args.stop:g} deg, {result['elapsed_s'] * 1e3:.1f} ms")
        _print_table(result["points"], "flexion_deg", "flex deg")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="acldss", description="ACL reconstruction decision support")
    sub = p.add_subparsers(dest="command", required=True)

    model = sub.add_parser("model", help="model files").add_subparsers(dest="action", required=True)
    check = model.add_parser("check", help="validate a model file and summarise it")
    check.add_argument("path", nargs="?", help="model file (default: the generic knee)")
    check.set_defaults(func=cmd_model_check)
    export = model.add_parser("export-osim", help="write the knee as an OpenSim 4 model")
    export.add_argument("--model", help="model file (default: the generic knee)")
    export.add_argument("--out", required=True, help="the .osim file to write (meshes go beside it)")
    export.set_defaults(func=cmd_model_export_osim)
    imp = model.add_parser("import-osim", help="read an OpenSim knee into a model file")
    imp.add_argument("path", help="the .osim file (meshes it names are read from beside it)")
    imp.add_argument("--out", required=True, help="the model file (.toml) to write")
    imp.set_defaults(func=cmd_model_import_osim)

    sim = sub.add_parser("simulate", help="run a protocol").add_subparsers(dest="protocol", required=True)
    lach = sim.add_parser("lachman", help="simulated Lachman test")
    lach.add_argument("--flexion", type=float, default=25.0, help="knee flexion in degrees (default 25)")
    lach.add_argument("--forces", type=_floats, default=[0, 30, 67, 89, 100, 134], help="load levels in N")
    lach.add_argument("--solver", choices=["static", "dynamic"], default="static")
    lach.set_defaults(func=cmd_simulate_lachman)
    flex = sim.add_parser("flexion", help="passive flexion-extension")
    flex.add_argument("--start", type=float, default=80.0, help="degrees (default 80)")
    flex.add_argument("--stop", type=float, default=0.0, help="degrees (default 0)")
    flex.add_argument("--step", type=float, default=1.0, help="degrees (default 1)")
    flex.set_defaults(func=cmd_simulate_flexion)
    for s in (lach, flex):
        s.add_argument("--model", help="model file (default: the generic knee)")
        s.add_argument("--acl-deficient", action="store_true", help="remove both ACL bundles")
        s.add_argument("--json", action="store_true", help="print JSON instead of a table")
    return p


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `acldss ... | head` ends quietly
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except ModelFileError as err:
        for problem in err.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ConvergenceError as err:
        print(f"error: simulation did not converge: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
