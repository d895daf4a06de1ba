"""The ``acldss`` command."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
from pathlib import Path

import numpy as np

from .knee.errors import ConvergenceError
from .knee.geometry import bone_meshes, plateau_mesh
from .knee.model import acl_deficient, compile_model
from .knee.schema import DEFAULT_MODEL, load_spec
from .outcomes import classify
from .planning.candidates import GRAFT_STIFFNESS_N_PER_MM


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


def cmd_model_landmarks(args) -> int:
    from .knee.landmarks import landmarks_report
    from .knee.measured import load_measured_knee, shape_model_folder

    folder = Path(args.shape_model) if args.shape_model else shape_model_folder()
    if not (folder / "mean").is_dir():
        raise ValueError(f"shape-model: {folder} holds no shape model (a mean/ folder); give --shape-model or "
                         "ACLDSS_SHAPE_MODEL")
    report = landmarks_report(load_measured_knee(folder, args.knee))
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{report['knee']} knee: native ACL footprints in surgeons' conventions, beside the published values")
    for bundle, where in report["native_footprints"].items():
        for side, figures in (("tibial", where["tibial"]), ("femoral", where["femoral"])):
            for name, figure in figures.items():
                if not isinstance(figure, dict):
                    print(f"  {bundle:6s} {side:7s} {name:18s} {figure}")
                    continue
                published = figure.get("published") or {}
                mean, sd = published.get("mean"), published.get("sd")
                within = {True: "within", False: "OUTSIDE", None: "no SD"}[figure.get("within_published")]
                value = f"{figure['value']:g}"
                reference = f"{mean:g} +/- {sd:g}" if sd is not None else (f"{mean:g}" if mean is not None else "-")
                print(f"  {bundle:6s} {side:7s} {name:18s} {value:>7s}  published {reference:12s} {within:8s} "
                      f"{published.get('source', '')[:60]}")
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


def _progress_bar(fraction: float, message: str) -> None:
    if sys.stderr.isatty():
        filled = int(30 * fraction)
        print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {fraction * 100:3.0f}% {message:50s}", end="",
              file=sys.stderr, flush=True)


def _examination(args, generic):
    """The examination to fit: the --exam file, or the one the older inputs make."""
    from .calibration.inputs import Examination, Patient, read_exam, read_lachman, read_mri, read_patient

    if args.exam:
        if args.lachman or args.contralateral or args.patient or args.mri:
            raise ValueError("--exam: give the examination file alone (it holds the patient, MRI and tests)")
        return read_exam(args.exam)
    if not args.lachman:
        raise ValueError("calibrate: give --exam EXAM.json, or --lachman (and optionally --contralateral)")
    reference = generic.reference_subject
    patient = read_patient(args.patient) if args.patient else Patient(
        height_m=reference.height_m, mass_kg=reference.mass_kg, side=generic.side)
    contralateral = read_lachman(args.contralateral, "contralateral") if args.contralateral else None
    return Examination.of_lachman(patient, read_lachman(args.lachman, "injured"), contralateral,
                                  read_mri(args.mri) if args.mri else None)


def cmd_calibrate(args) -> int:
    from .calibration import GenericTwin, calibrate_exam
    from .knee.schema import write_spec

    generic = load_spec(args.model or DEFAULT_MODEL)
    result = calibrate_exam(generic, _examination(args, generic), starts=args.starts, seed=args.seed,
                            progress=_progress_bar)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    summary = result.summary()
    files = {}
    if args.out:
        out = Path(args.out)
        files = {"injured": out, "intact_twin": out.with_name(f"{out.stem}-intact-twin{out.suffix or '.toml'}")}
        write_spec(result.injured, files["injured"])
        write_spec(result.intact_twin, files["intact_twin"])
    if args.json:
        extra = {"model_files": {k: str(v) for k, v in files.items()}} if files else {}
        print(json.dumps(summary.model_dump(mode="json") | extra, indent=1))
        return 0
    degrees = f", {summary.rms_deg:.2f} deg" if summary.rms_deg is not None else ""
    print(f"fit RMS {summary.rms_mm:.3f} mm{degrees} over {len(summary.tests)} test(s); {summary.starts} starts, "
          f"{summary.near_optimal} near-optimal, {summary.evaluations} simulations, {summary.elapsed_s:.1f} s")
    for t in summary.tests:
        print(f"\n{t.kind} ({t.knee} knee, {t.flexion_deg:g} deg): RMS {t.rms:.2f} {t.unit} "
              f"(noise assumed {t.noise:g} {t.unit})")
        load = "moment N m" if t.unit == "deg" else "force N"
        print(f"{load:>10s} {'measured':>9s} {'fitted':>8s}")
        for p in t.points:
            print(f"{p.load:10.1f} {p.measured:9.2f} {p.fitted:8.2f}")
    flagged = set(summary.unidentifiable)
    print(f"\n{'bundle':8s} {'k N':>8s} {'ref strain':>11s}   (* the test cannot identify it)")
    for name, v in summary.parameters.items():
        k_flag = "*" if f"{name}.stiffness_n" in flagged else " "
        s_flag = "*" if f"{name}.reference_strain" in flagged else " "
        print(f"{name:8s} {v.stiffness_n:8.0f}{k_flag} {v.reference_strain:10.3f}{s_flag}")
    check = summary.dynamic_check
    print(f"\ndynamic solver at the optimum: max difference {check.max_difference_mm:.3f} mm "
          f"({'agrees' if check.agrees else 'DISAGREES'})")
    print(f"identifiable: {', '.join(summary.identifiable) or 'none'}")
    twin = summary.intact_twin
    print("intact twin: " + (twin.acl if isinstance(twin, GenericTwin) else
                             f"ACL {twin.acl}; " + ", ".join(f"{b}: k {v.stiffness_n:.0f} N, ref strain "
                                                              f"{v.reference_strain:.3f}"
                                                              for b, v in twin.parameters.items())))
    for label, path in files.items():
        print(f"wrote {label}: {path}")
    return 0


def cmd_plan(args) -> int:
    from .planning import plan
    from .planning.cache import ResultCache
    from .planning.candidates import PlanOptions
    from .planning.table import strain_error_tables

    injured, intact = _knees_of(args)
    options = PlanOptions()
    if args.candidates:
        from .calibration.inputs import read_json_as

        options = read_json_as(PlanOptions, args.candidates)
    if (off := options.site_off_plateau(intact.spec)) is not None:
        raise ValueError(f"candidates: {'.'.join(map(str, off[0]))}: {off[1]}")
    if args.uncertainty:
        from .planning.uncertainty import plan_under_uncertainty

        result = plan_under_uncertainty(injured, intact, options, args.uncertainty, args.seed, progress=_progress_bar,
                                        gait=_walking_loads())
    else:
        result = plan(injured, intact, options, progress=_progress_bar, cache=None if args.no_cache else ResultCache(),
                      gait=_walking_loads())
    if sys.stderr.isatty():
        print(file=sys.stderr)
    if args.json:
        print(result.model_dump_json())
        return 0
    if args.table:
        print(strain_error_tables(result))
        return 0
    ref = result.reference.lachman
    print(f"{len(result.candidates)} candidates in {result.elapsed_s:.1f} s; intact knee: "
          f"{ref.att_89_mm:.2f} mm at 89 N, {ref.att_134_mm:.2f} mm at 134 N")
    print(f"{'rank':>4s} {'candidate':24s} {'strain err':>10s} {'134 N diff':>10s} {'IKDC':>4s} {'gait peak':>9s} "
          f"{'slack':>6s} pareto")
    for e in result.candidates[: args.top]:
        gait = e.activities["gait"]
        odds = (f"  p_best {e.p_best:4.2f}, rank {e.rank_interval[0]}-{e.rank_interval[1]}"
                if e.p_best is not None else "")
        print(f"{e.rank:4d} {e.id:24s} {e.ranking_error:10.3f} {e.lachman.difference_from_intact_mm:+10.2f}"
              f" {e.lachman.ikdc_grade:>4s} {gait.peak_graft_strain * 100:8.1f}% "
              f"{gait.slack_fraction * 100:5.0f}% {'yes' if e.pareto else '   '}{odds}")
    print(f"\nrecommended: {result.candidates[0].name}\n{result.candidates[0].why}")
    if result.uncertainty is not None:
        print(result.uncertainty.summary)
    for failure in result.failed:
        print(f"not simulated: {failure.id}: {failure.error}")
    return 0


def _knees_of(args):
    from .knee.model import load_model
    from .planning import knees_for

    model = load_model(args.model)
    twin_path = Path(args.model).with_name(f"{Path(args.model).stem}-intact-twin.toml") if args.model else None
    return knees_for(model, load_model(twin_path) if twin_path is not None and twin_path.exists() else None)


def _tension(args):
    from .planning.candidates import Pretension, RestingLength

    if args.resting_length is not None:
        return RestingLength(resting_length_change_pct=args.resting_length)
    return Pretension(pretension_n=40.0 if args.pretension is None else args.pretension,
                      fixation_flexion_deg=args.fixation)


def _offsets(text: str, size: int, name: str) -> list[list[float]]:
    try:
        out = [[float(v) for v in part.split(",")] for part in text.split(";") if part.strip()]
    except ValueError:
        raise ValueError(f"{name}: give numbers, e.g. \"0,0;5,-2\"") from None
    if not out or any(len(o) != size or not all(map(math.isfinite, o)) for o in out):
        raise ValueError(f"{name}: each position is {size} finite numbers separated by commas")
    return out


def _candidate_line(e) -> str:
    gait = e.activities["gait"]
    return (f"{e.id:28s} {e.ranking_error:10.3f} {e.lachman.difference_from_intact_mm:+10.2f} {e.lachman.ikdc_grade:>4s} "
            f"{gait.peak_graft_strain * 100:8.1f}% {gait.slack_fraction * 100:5.0f}%")


CANDIDATE_HEADER = f"{'candidate':28s} {'strain err':>10s} {'134 N diff':>10s} {'IKDC':>4s} {'gait peak':>9s} {'slack':>6s}"


def cmd_plan_what_if(args) -> int:
    from .planning.explore import Position, what_if

    tibial = _offsets(args.tibial, 2, "tibial")
    femoral = _offsets(args.femoral, 3, "femoral") if args.femoral else [[0.0, 0.0, 0.0]]
    if len(femoral) not in (1, len(tibial)):
        raise ValueError("femoral: give one femoral position, or one per tibial position")
    femoral = femoral * len(tibial) if len(femoral) == 1 else femoral
    positions = [Position(bundles=args.bundles, tibial_offset_mm=t, femoral_offset_mm=f, graft=args.graft,
                          tension=_tension(args)) for t, f in zip(tibial, femoral, strict=True)]
    result = what_if(*_knees_of(args), [p.candidate() for p in positions], args.flexion)
    if args.json:
        print(result.model_dump_json())
        return 0
    print(f"{CANDIDATE_HEADER} {'time':>8s}")
    for e in result.candidates:
        print(f"{_candidate_line(e)} {e.elapsed_s * 1e3:6.0f} ms")
    for failure in result.failed:
        print(f"not simulated: {failure.id}: {failure.error}")
    return 0 if result.candidates else 3


def cmd_plan_optimise(args) -> int:
    from .planning.explore import optimise

    result = optimise(*_knees_of(args), args.bundles, args.graft, _tension(args), args.flexion, args.femoral_free)
    if args.json:
        print(result.model_dump_json())
        return 0
    best = result.best
    print(f"{result.evaluations} positions simulated in {result.elapsed_s:.1f} s; the grid's best, {result.grid_best_id}, "
          f"has strain error {result.grid_best_error:.3f}")
    print(CANDIDATE_HEADER)
    print(_candidate_line(best))
    print(f"optimum: tibial offset [{best.tibial_offset_mm[0]:+.2f}, {best.tibial_offset_mm[1]:+.2f}] mm"
          + (f", femoral [{best.femoral_offset_mm[0]:+.2f}, {best.femoral_offset_mm[1]:+.2f}] mm"
             if args.femoral_free else ""))
    print("within 5 % of it: tibial offsets " + " ".join(f"[{a:+.1f},{b:+.1f}]" for a, b in result.region_tibial_mm))
    return 0


def cmd_migrate(args) -> int:
    from .db.migrate import upgrade

    upgrade()
    print("database at the latest schema")
    return 0


def cmd_user_create(args) -> int:
    from .db.accounts import UsernameTaken, create_user, password_problem
    from .db.migrate import upgrade
    from .db.session import new_session

    password = sys.stdin.readline().rstrip("\n")
    if (problem := password_problem(password)) is not None:  # before the migrations: nothing to undo
        print(f"error: password: {problem} (read from standard input)", file=sys.stderr)
        return 2
    upgrade()
    try:
        with new_session() as session, session.begin():
            create_user(session, args.username, password, args.role)
    except UsernameTaken as err:
        print(f"error: username: {err}", file=sys.stderr)
        return 2
    print(f"created {args.role} {args.username}")
    return 0


def cmd_worker(args) -> int:
    from .db.migrate import upgrade
    from .jobs.worker import reap_once, run_workers

    upgrade()
    reap_once()
    run_workers(args.workers)
    return 0


def _has_users() -> bool:
    from sqlalchemy import select

    from .db.models import User
    from .db.session import new_session

    with new_session() as session:
        return session.scalar(select(User.id).limit(1)) is not None


def serve_banner(host: str, port: int, viewer_port: int, workers: int, data_dir) -> str:
    """The line serve starts with: where the web app, the API, its OpenAPI document and the
    viewers answer (the app has no /docs page: FastAPI's would load a CDN's scripts)."""
    app = f"http://{host}:{port}"
    return (f"acldss: web app on {app}/, API on {app}/api/v1 (its OpenAPI document at {app}/openapi.json); "
            f"plan viewers on their own origin http://{host}:{viewer_port}/viewer/<token>/ "
            f"(POST .../plans/<job>/viewer for a link); {workers} local worker(s); data in {data_dir}")


def cmd_serve(args) -> int:
    import os
    import subprocess

    from .config import settings
    from .db.migrate import upgrade
    from .jobs.worker import start_reaper_thread
    from .process_tree import descendants, stop_all

    # the app's processes read their listeners' ports from the environment (api/origins.py)
    os.environ["ACLDSS_PORT"], os.environ["ACLDSS_VIEWER_PORT"] = str(args.port), str(args.viewer_port)
    os.environ.setdefault("ACLDSS_WORKERS", str(max(args.workers, 1)))  # the dispatcher's defaults follow it
    settings.cache_clear()
    upgrade()
    config = settings()
    env = {**os.environ, "ACLDSS_DATA_DIR": str(config.data_dir)}
    if args.workers > 0:
        # in serve's process group (Ctrl-C or a signal to the group stops it too); serve stops it as it ends
        subprocess.Popen([sys.executable, "-m", "acldss.cli", "worker", "--workers", str(args.workers)], env=env)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    start_reaper_thread()
    print(serve_banner(args.host, args.port, args.viewer_port, args.workers, config.data_dir), flush=True)
    if not _has_users():
        print("no users yet: create the first admin with  acldss user create --username admin --role admin",
              flush=True)
    try:
        _run_listeners(args.host, args.port, args.viewer_port, args.api_workers,
                       config.trusted_proxies if args.forwarded_allow_ips is None else args.forwarded_allow_ips)
    finally:
        # the worker and its job processes, the API processes' engine and fork-server processes
        stop_all(descendants(os.getpid()), grace_s=30.0)
    return 0


def cmd_demo(args) -> int:
    """serve on a demo folder of its own, with a demo clinician and two example patients
    calibrated and planned through the API (acldss/demo.py)."""
    from . import demo

    if args.workers < 1:
        raise ValueError("workers: the demo's calibrations and plans need at least one local worker")
    folder = demo.demo_folder(args.data_dir, reset=args.reset)
    examples = demo.example_patients(demo.examples_folder(args.examples))
    set_aside = demo.use_folder(folder)
    user_id, password = demo.demo_clinician()
    url = f"http://{args.host}:{args.port}/"
    print(f"acldss demo: data in {folder} (the demo's own: not your data folder)", flush=True)
    if set_aside:
        print(f"demo: {', '.join(set_aside)} set aside: the demo keeps its database, queue and key in its folder",
              flush=True)
    if password is not None:
        print(f"demo: log in at {url} as {demo.USERNAME} with the password {password}  (shown this once: keep it, "
              "or start afresh with acldss demo --reset)", flush=True)
    else:
        print(f"demo: log in at {url} as {demo.USERNAME} with the password printed when this folder was made "
              "(forgotten? acldss demo --reset starts afresh with a new one)", flush=True)
    demo.seed_in_background(args.host, args.port, user_id, examples)
    return cmd_serve(args)


def _exit_on_sigterm(signum, frame) -> None:
    """SIGTERM as an exit that runs serve's clean-up (uvicorn re-raises the signal it caught
    once it has shut down; the default action would end serve with its children running)."""
    raise SystemExit(128 + signum)


API_START_S = 90  # an API process imports the engine before it answers the supervisor's pings: ~15 s on a
# loaded 2-core machine; at uvicorn's default of 5 s processes were killed and restarted mid-import


# the largest websocket message uvicorn reads (its default 16 MiB let four bogus first messages of
# a what-if socket hold the event loop): viser's client messages and a what-if position are a few kB
WS_MAX_SIZE = 2**20


def _run_listeners(host: str, port: int, viewer_port: int, processes: int, trusted_proxies: str) -> None:
    """The app's and the viewer's listeners served by the same processes (one app that tells
    them apart by the port a request came in on: api/middleware.ListenerGate), so a plan's
    viewer and the deletion of its patient meet in one process.  X-Forwarded-For is read only
    from ``trusted_proxies`` (uvicorn would believe it from 127.0.0.1 by default, and any local
    client could then claim any address to the log-in throttle)."""
    import uvicorn
    from uvicorn.supervisors import Multiprocess

    config = uvicorn.Config("acldss.api.app:create_app", factory=True, host=host, port=port, workers=processes,
                            proxy_headers=bool(trusted_proxies), forwarded_allow_ips=trusted_proxies or None,
                            log_level="warning", timeout_worker_healthcheck=API_START_S, ws_max_size=WS_MAX_SIZE)
    sockets = [config.bind_socket(),
               uvicorn.Config(config.app, host=host, port=viewer_port, log_level="warning").bind_socket()]
    try:
        if processes > 1:
            Multiprocess(config, sockets=sockets).run()
        else:
            uvicorn.Server(config).run(sockets=sockets)
    except KeyboardInterrupt:
        pass


def _read_plan(path: str):
    from pydantic import ValidationError

    from .planning.result import PlanResult

    try:
        return PlanResult.model_validate_json(Path(path).read_bytes())
    except FileNotFoundError:
        raise ValueError(f"plan: {path} not found") from None
    except ValidationError as err:
        raise ValueError(f"plan: {path} is not what `acldss plan --json` prints ({err.error_count()} problems, "
                         f"the first: {err.errors()[0]['msg']})") from None


def cmd_viewer(args) -> int:
    plan = _read_plan(args.plan)
    if args.action == "export":
        from .viewer.export import export_html

        print(f"wrote {export_html(plan, args.out)}")
        return 0
    import time

    from .viewer.app import PlanViewer

    viewer = PlanViewer(plan, host=args.host, port=args.port)
    print(f"viewer on http://{args.host}:{viewer.port}/ (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        viewer.stop()


def cmd_report_batch(args) -> int:
    from .planning.candidates import PlanOptions
    from .reports.batch import run_batch

    options = PlanOptions()
    if args.plan_options:
        from .calibration.inputs import read_json_as

        options = read_json_as(PlanOptions, args.plan_options)
    rows = run_batch(args.input, args.out, workers=args.workers, starts=args.starts, options=options, gait=_walking_loads(),
                     progress=_progress_bar)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    failed = [r for r in rows if r.status != "ok"]
    print(f"{len(rows) - len(failed)} of {len(rows)} reports written to {args.out} (summary.csv)")
    for r in failed:
        print(f"  {r.code}: {r.error}")
    return 0


def _print_table(points, key, key_label):
    names = list(points[0].ligaments)
    header = f"{key_label:>8s} {'ant mm':>7s} {'int deg':>8s} " + " ".join(f"{n:>13s}" for n in names)
    print(header)
    print(" " * 26 + " ".join(f"{'strain  N':>13s}" for _ in names))
    for p in points:
        cells = " ".join(f"{p.ligaments[n].strain:6.3f} {p.ligaments[n].force_n:6.1f}" for n in names)
        print(f"{getattr(p, key):8.1f} {p.anterior_translation_mm:7.2f} {p.internal_rotation_deg:8.2f} {cells}")


def cmd_graft_study(args) -> int:
    """Dissertation Figure 3.4 on the knee: native-graft reconstructions and resting lengths."""
    from .planning import knees_for
    from .planning.graft_study import graft_study

    result = graft_study(*knees_for(_model(args)), args.flexion)
    if args.json:
        print(result.model_dump_json(indent=1))
        return 0
    print(f"Lachman at {args.flexion:g} deg, anterior translation (mm); dissertation Figure 3.4: a single anterior "
          f"bundle holds the knee to about {result.dissertation['single_bundle_at_100n_mm']:g} mm at 100 N, the "
          "posterior bundle adds little, the curve is very sensitive to resting length")
    print(f"{'':38s}" + " ".join(f"{f:>6.0f} N" for f in result.force_n))
    for label, curve in result.curves.items():
        print(f"{label:38s}" + " ".join(f"{x:8.2f}" for x in curve))
    return 0


def cmd_simulate_lachman(args) -> int:
    from .protocols.lachman import lachman

    if args.graft_study:
        return cmd_graft_study(args)

    result = lachman(_model(args), args.flexion, args.forces, args.solver, tone=args.tone)
    if args.json:
        print(result.model_dump_json(indent=1))
    else:
        print(f"Lachman at {args.flexion:g} deg flexion, {args.solver} solver, {args.tone} patient, "
              f"{result.elapsed_s * 1e3:.1f} ms")
        _print_table(result.points, "force_n", "force N")
    return 0


STRESS_KINDS = {"drawer": ("anterior_drawer", "posterior_drawer"), "varus-valgus": ("varus_stress", "valgus_stress"),
                "rotation": ("internal_rotation", "external_rotation")}


def cmd_simulate_stress(args) -> int:
    """A drawer, varus-valgus or rotation test, in the direction asked."""
    from .protocols.stress import simulate

    first, second = STRESS_KINDS[args.protocol]
    kind = first if args.direction in first else second
    result = simulate(_model(args), kind, args.flexion, args.levels)
    if args.json:
        print(result.model_dump_json(indent=1))
        return 0
    print(f"{kind.replace('_', ' ')} at {result.flexion_deg:g} deg flexion, {result.elapsed_s * 1e3:.1f} ms")
    names = list(result.points[0].ligaments)
    print(f"{'load ' + result.load_unit:>9s} {result.reading:>24s} " + " ".join(f"{n:>7s}" for n in names))
    for p in result.points:
        print(f"{p.load:9.1f} {p.reading:24.2f} " + " ".join(f"{p.ligaments[n].force_n:7.1f}" for n in names))
    print("(ligament columns: force in N)")
    return 0


def cmd_simulate_pivot_shift(args) -> int:
    """The robotic studies' combined valgus and internal load at each flexion angle."""
    from .protocols.pivot_shift import pivot_shift

    result = pivot_shift(_model(args), args.flexion, args.valgus, args.internal)
    if args.json:
        print(result.model_dump_json(indent=1))
    else:
        print(f"pivot shift: {result.valgus_nm:g} N m valgus with {result.internal_nm:g} N m internal torque, "
              f"flexion held, {result.elapsed_s:.1f} s")
        print(f"{'flex deg':>8s} {'anterior mm':>11s} {'lateral mm':>10s} {'internal deg':>12s} {'valgus deg':>10s}")
        for p in result.points:
            print(f"{p.flexion_deg:8.0f} {p.anterior_translation_mm:11.2f} {p.lateral_anterior_translation_mm:10.2f} "
                  f"{p.internal_rotation_deg:12.2f} {p.valgus_deg:10.2f}")
    for way in result.gave_way:
        print(f"the knee gives way at {way.flexion_deg:g} deg: {way.why}", file=sys.stderr)
    return 3 if result.gave_way else 0


def cmd_simulate_flexion(args) -> int:
    from .protocols.flexion import passive_flexion

    result = passive_flexion(_model(args), args.start, args.stop, args.step)
    if args.json:
        print(result.model_dump_json(indent=1))
    else:
        print(f"passive flexion {args.start:g} -> {args.stop:g} deg, {result.elapsed_s * 1e3:.1f} ms")
        _print_table(result.points, "flexion_deg", "flex deg")
    return 0


def _walking_loads():
    """The configured walking trial's knee loads at a plan's instants, for the gait column."""
    from .config import gait_trial
    from .gait.inverse_dynamics import loads_in
    from .planning.gait import PLAN_POINTS

    return loads_in(gait_trial(), PLAN_POINTS)


def _trial(args):
    """The walking trial the arguments name, or the configured one."""
    from .config import gait_trial
    from .gait.inverse_dynamics import Trial

    if args.ik or args.grf:
        if not (args.ik and args.grf):
            raise ValueError("--ik and --grf: give both the motion and the force plate file")
        return Trial.files(args.ik, args.grf, args.external_loads, args.osim)
    if (folder := gait_trial()) is None:
        raise ValueError("no walking trial: give --ik FILE --grf FILE, or set ACLDSS_GAIT_TRIAL to a trial's folder")
    return Trial.in_directory(folder)


def cmd_simulate_activity(args) -> int:
    """Ligament strain intervals over a measured gait cycle (dissertation chapter 5)."""
    import numpy as np

    from .gait.inverse_dynamics import knee_loads
    from .gait.simulate import simulate_gait

    knee = _model(args)
    body = knee.spec.reference_subject
    loads = knee_loads(_trial(args)).scaled(body.mass_kg, body.height_m)
    result = simulate_gait(knee, loads, samples=args.samples, rng=np.random.default_rng(args.seed))
    if args.json:
        print(result.model_dump_json(indent=1))
        return 0
    print(f"gait: the trial's loads scaled to {result.body_mass_kg:g} kg, {result.stature_m:.2f} m; toe off at "
          f"{result.toe_off_pct:.0f} %; {result.elapsed_s:.2f} s")
    shown = [n for n in ("aACL", "pACL", "graft_AM", "graft_PL") if n in result.points[0].ligaments]
    muscles = list(result.points[0].muscles)
    print(f"{'%':>4s} {'phase':6s} {'flex':>6s} {'M flex':>7s} " + " ".join(f"{n + ' N':>13s}" for n in shown + muscles))
    for p in result.points:
        cells = [f"{p.ligaments[n].force_min_n:6.0f}-{p.ligaments[n].force_max_n:<6.0f}" for n in shown]
        cells += [f"{p.muscles[n].min_n:6.0f}-{p.muscles[n].max_n:<6.0f}" for n in muscles]
        print(f"{p.percent_cycle:4.0f} {p.phase:6s} {p.flexion_deg:6.1f} {p.knee_load.moment_nm[0]:7.1f} "
              + " ".join(f"{c:>13s}" for c in cells))
    for warning in result.warnings:
        print(f"note: {warning}")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="acldss", description="ACL reconstruction decision support")
    sub = p.add_subparsers(dest="command", required=True)

    model = sub.add_parser("model", help="model files").add_subparsers(dest="action", required=True)
    check = model.add_parser("check", help="validate a model file and summarise it")
    check.add_argument("path", nargs="?", help="model file (default: the generic knee)")
    check.set_defaults(func=cmd_model_check)
    marks = model.add_parser("landmarks", help="the native ACL footprints in surgeons' conventions on a measured "
                                               "knee, beside the published values")
    marks.add_argument("--knee", default="mean", help="the shape model's mean, or a cohort knee S001..S020")
    marks.add_argument("--shape-model", help="the shape model's folder (default: ACLDSS_SHAPE_MODEL, else the "
                                             "shared data beside the checkout)")
    marks.add_argument("--json", action="store_true")
    marks.set_defaults(func=cmd_model_landmarks)
    export = model.add_parser("export-osim", help="write the knee as an OpenSim 4 model")
    export.add_argument("--model", help="model file (default: the generic knee)")
    export.add_argument("--out", required=True, help="the .osim file to write (meshes go beside it)")
    export.set_defaults(func=cmd_model_export_osim)
    imp = model.add_parser("import-osim", help="read an OpenSim knee into a model file")
    imp.add_argument("path", help="the .osim file (meshes it names are read from beside it)")
    imp.add_argument("--out", required=True, help="the model file (.toml) to write")
    imp.set_defaults(func=cmd_model_import_osim)

    serve = sub.add_parser("serve", help="migrate the database, start the API and local workers")
    serve.set_defaults(func=cmd_serve)
    demo = sub.add_parser("demo", help="serve on a demo data folder with a demo clinician and two example patients "
                                       "calibrated and planned (its password printed once)")
    demo.add_argument("--data-dir", default="var-demo",
                      help="the demo's own data folder (default ./var-demo; never the real one)")
    demo.add_argument("--reset", action="store_true", help="empty the demo folder first: new clinician and patients")
    demo.add_argument("--examples", help="the example files (default: the repository's examples/)")
    demo.set_defaults(func=cmd_demo)
    for sp in (serve, demo):
        sp.add_argument("--host", default="127.0.0.1")
        sp.add_argument("--port", type=int, default=8000, help="the web app and API (default 8000)")
        sp.add_argument("--viewer-port", type=int, default=8001,
                        help="the 3D viewer, on an origin of its own so its script cannot reach the app (default 8001)")
        sp.add_argument("--workers", type=int, default=2,
                        help="local job workers (0: none)" if sp is serve else "local job workers (at least 1)")
        sp.add_argument("--api-workers", type=int, default=2, help="API server processes (default 2)")
        sp.add_argument("--forwarded-allow-ips", metavar="ADDRESSES",
                        help="the reverse proxies whose X-Forwarded-For names the client (comma-separated "
                             "addresses or networks; default ACLDSS_TRUSTED_PROXIES, else none)")
    work = sub.add_parser("worker", help="run job workers (for more machines)")
    work.add_argument("--workers", type=int, default=2)
    work.set_defaults(func=cmd_worker)
    migrate = sub.add_parser("migrate", help="bring the database to the latest schema")
    migrate.set_defaults(func=cmd_migrate)
    user = sub.add_parser("user", help="accounts").add_subparsers(dest="action", required=True)
    create = user.add_parser("create", help="make a user; the password is read from standard input")
    create.add_argument("--username", required=True)
    create.add_argument("--role", choices=["admin", "clinician"], required=True)  # db.models.Role
    create.set_defaults(func=cmd_user_create)

    cal = sub.add_parser("calibrate", help="fit the knee to a patient's examination (eq. 3.7 over every test)")
    cal.add_argument("--exam", help="the examination: JSON with patient, mri and tests of both knees (README)")
    cal.add_argument("--lachman", help="or only the injured knee's Lachman test: CSV or JSON")
    cal.add_argument("--contralateral", help="the healthy knee's test: CSV or JSON")
    cal.add_argument("--patient", help="JSON: height_m, mass_kg, side (sex, birth_year)")
    cal.add_argument("--mri", help="JSON: acl_length_mm, pcl_length_mm, mcl_length_mm, lcl_length_mm")
    cal.add_argument("--model", help="generic model file (default: the generic knee)")
    cal.add_argument("--starts", type=int, default=8, help="optimiser starts (default 8)")
    cal.add_argument("--seed", type=int, default=0, help="seed of the Sobol starts (default 0)")
    cal.add_argument("--out", help="write the calibrated knee here, and its intact twin beside it")
    cal.add_argument("--json", action="store_true", help="print JSON instead of a table")
    cal.set_defaults(func=cmd_calibrate)

    pl = sub.add_parser("plan", help="simulate candidate grafts and rank them against the intact knee")
    pl.add_argument("--model", help="a calibrated knee (its intact twin beside it) or an intact knee "
                                    "(default: the generic knee)")
    pl.add_argument("--candidates", help="JSON of plan options (default: the dissertation's sweep)")
    pl.add_argument("--table", action="store_true", help="print the Table 3.4 grids")
    pl.add_argument("--json", action="store_true", help="print the whole result as JSON")
    pl.add_argument("--top", type=int, default=10, help="candidates to list (default 10)")
    pl.add_argument("--no-cache", action="store_true", help="recompute every candidate")
    pl.add_argument("--uncertainty", type=int, metavar="N", help="also plan over N knees drawn from the "
                    "calibration's posterior: each candidate's probability of ranking first and rank interval")
    pl.add_argument("--seed", type=int, default=0, help="of the posterior samples (default 0)")
    pl.set_defaults(func=cmd_plan)
    explore = pl.add_subparsers(dest="action", required=False, metavar="{what-if,optimise}")
    what = explore.add_parser("what-if", help="simulate named tunnel positions, each judged as in a plan")
    what.add_argument("--tibial", required=True, help='tibial offsets mm, "anterior,lateral;anterior,lateral;..."')
    what.add_argument("--femoral", help='femoral offsets mm, "anterior,superior,lateral;..." (one, or one per tibial)')
    opt = explore.add_parser("optimise", help="the tunnel position that minimises the plan's criterion (nlopt)")
    opt.add_argument("--femoral-free", action="store_true", help="move the femoral tunnel too (within 5 mm)")
    for sp, func in ((what, cmd_plan_what_if), (opt, cmd_plan_optimise)):
        sp.add_argument("--model", help="a calibrated knee (its intact twin beside it) or an intact knee")
        sp.add_argument("--bundles", choices=["single", "double", "am_augmentation"], default="single")
        sp.add_argument("--graft", choices=sorted(GRAFT_STIFFNESS_N_PER_MM), default="bptb")
        tension = sp.add_mutually_exclusive_group()
        tension.add_argument("--pretension", type=float, help="N at fixation (default 40)")
        tension.add_argument("--resting-length", type=float, help="zero-load length change from native, %%")
        sp.add_argument("--fixation", type=float, default=30.0, help="fixation flexion, deg (default 30)")
        sp.add_argument("--flexion", type=float, default=25.0, help="Lachman test flexion, deg (default 25)")
        sp.add_argument("--json", action="store_true", help="print JSON instead of a table")
        sp.set_defaults(func=func)

    view = sub.add_parser("viewer", help="show a plan in 3D (viser), or export it as one HTML file")
    view.add_argument("action", nargs="?", choices=["serve", "export"], default="serve")
    view.add_argument("--plan", required=True, help="what `acldss plan --json` printed")
    view.add_argument("--host", default="127.0.0.1", help="viser has no login: keep it on 127.0.0.1")
    view.add_argument("--port", type=int, default=8080)
    view.add_argument("--out", default="scene.html", help="for export: the HTML file to write")
    view.set_defaults(func=cmd_viewer)

    report = sub.add_parser("report", help="patient reports").add_subparsers(dest="action", required=True)
    batch = report.add_parser("batch", help="calibrate, plan and report every patient of a CSV or folder")
    batch.add_argument("--input", required=True, help="patients.csv (a row per Lachman point) or a folder of JSON")
    batch.add_argument("--out", required=True, help="folder for the PDFs, HTML and summary.csv")
    batch.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    batch.add_argument("--starts", type=int, default=8, help="calibration starts per patient")
    batch.add_argument("--plan-options", help="JSON of plan options (default: the dissertation's sweep)")
    batch.set_defaults(func=cmd_report_batch)

    sim = sub.add_parser("simulate", help="run a protocol").add_subparsers(dest="protocol", required=True)
    lach = sim.add_parser("lachman", help="simulated Lachman test")
    lach.add_argument("--flexion", type=float, default=25.0, help="knee flexion in degrees (default 25)")
    lach.add_argument("--forces", type=_floats, default=[0, 30, 67, 89, 100, 134], help="load levels in N")
    lach.add_argument("--solver", choices=["static", "dynamic"], default="static")
    lach.add_argument("--tone", choices=["relaxed", "guarding"], default="relaxed",
                      help="muscle tone: the model's relaxed tone, or hamstrings guarding at 10 %% of maximum")
    lach.add_argument("--graft-study", action="store_true",
                      help="dissertation Figure 3.4: native-graft reconstructions, one and two bundles, and both "
                           "bundles' resting length changed by -4 to +4 %%")
    lach.set_defaults(func=cmd_simulate_lachman)
    flex = sim.add_parser("flexion", help="passive flexion-extension")
    flex.add_argument("--start", type=float, default=80.0, help="degrees (default 80)")
    flex.add_argument("--stop", type=float, default=0.0, help="degrees (default 0)")
    flex.add_argument("--step", type=float, default=1.0, help="degrees (default 1)")
    flex.set_defaults(func=cmd_simulate_flexion)
    activity = sim.add_parser("activity", help="ligament strain intervals over a measured walking trial, for every "
                                               "muscle coordination that can produce it")
    activity.add_argument("--activity", choices=["gait"], default="gait")
    activity.add_argument("--ik", help="OpenSim inverse kinematics of the trial (.mot/.sto, the right leg's knee_r)")
    activity.add_argument("--grf", help="its force plates (.mot/.sto)")
    activity.add_argument("--external-loads", help="ExternalLoads .xml saying which plate loads which foot "
                                                   "(default: the one beside --grf that names it)")
    activity.add_argument("--osim", help="the OpenSim model the angles belong to (default: the .osim beside --ik)")
    activity.add_argument("--samples", type=int, default=0, help="hit-and-run members per instant besides the "
                                                                 "feasible set's vertices (default 0)")
    activity.add_argument("--seed", type=int, default=0, help="the samples' random seed")
    activity.set_defaults(func=cmd_simulate_activity)
    pivot = sim.add_parser("pivot-shift", help="the robotic studies' simulated pivot shift: a valgus moment and an "
                                                "internal torque together, flexion held")
    pivot.add_argument("--valgus", type=float, default=10.0, help="valgus moment in N m (default 10)")
    pivot.add_argument("--internal", type=float, default=5.0, help="internal torque in N m (default 5)")
    pivot.add_argument("--flexion", type=_floats, default=[0.0, 15.0, 30.0, 60.0, 90.0],
                       help="flexion angles in degrees (default 0,15,30,60,90)")
    pivot.set_defaults(func=cmd_simulate_pivot_shift)
    stress = []
    for name, (flexion, directions, unit) in {"drawer": (90.0, ("anterior", "posterior"), "N"),
                                              "varus-valgus": (30.0, ("varus", "valgus"), "N m"),
                                              "rotation": (90.0, ("internal", "external"), "N m")}.items():
        test = sim.add_parser(name, help=f"simulated {name} stress test ({' or '.join(directions)})")
        test.add_argument("--direction", choices=directions, default=directions[0])
        test.add_argument("--flexion", type=float, help=f"knee flexion in degrees (default {flexion:g})")
        test.add_argument("--levels", type=_floats, help=f"load levels in {unit} (default: the device's usual)")
        test.set_defaults(func=cmd_simulate_stress)
        stress.append(test)
    for s in (lach, flex, activity, pivot, *stress):
        s.add_argument("--model", help="model file (default: the generic knee)")
        s.add_argument("--acl-deficient", action="store_true", help="remove both ACL bundles")
        s.add_argument("--json", action="store_true", help="print JSON instead of a table")
    return p


SERVERS = ("serve", "demo", "worker")  # a client hanging up on them must not kill them (SIGPIPE stays ignored)


def main(argv: list[str] | None = None) -> int:
    os.umask(0o077)  # health data: every file acldss writes (database, queue, reports) is its user's alone
    args = parser().parse_args(argv)
    if args.command not in SERVERS:
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `acldss ... | head` ends quietly
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    except (ValueError, ConvergenceError) as err:  # ModelFileError, ValidationError, LaxityOutOfRange included
        failure = classify(err)
        for message in failure.messages:
            print(f"error: {message}", file=sys.stderr)
        return failure.exit_code


if __name__ == "__main__":
    sys.exit(main())
