"""`ridge fmus -o DIR`: build every ship-component FMU and validate each with fmpy."""
from __future__ import annotations



def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "fmus",
        help="build every ship-component FMU (FMI 2.0 co-simulation) and validate it",
        description=(
            "Build one FMI 2.0 co-simulation FMU per ship component listed in "
            "models.fmu_catalog.SHIP_COMPONENTS, written as DIR/<Component>.fmu (each file "
            "written atomically; an existing FMU of the same name is replaced), then check "
            "each with fmpy's validation (modelDescription schema, variable names, model "
            "structure, start values, causality/variability, units). Prints a table of "
            "name, path and problems; exits with status 1 if any FMU has a problem. "
            "The FMUs run Python: they import the components from the ice-ridge-dem package of "
            "the environment that built them (its folders are recorded in the FMU; "
            "RIDGE_FMU_PYTHONPATH overrides them). On Linux the binary is bound to this "
            "Python's libpython (needs cc, the Python headers and patchelf), so any FMI host "
            "loads the FMUs, not only Python ones. Builds are deterministic (GUID from the "
            "content and the project code it runs; SOURCE_DATE_EPOCH pins the generation "
            "date). The Python environment an FMU needs is declared in it and checked when a "
            "host instantiates it (one message saying what is missing). With --embed-code the "
            "FMU carries the project's code (models, dem_core) in its resources and needs only "
            "numpy, numba and scipy from the environment."
        ),
    )
    parser.add_argument("-o", "--output", required=True, metavar="DIR",
                        help="directory to write the .fmu files into (created if missing)")
    parser.add_argument("--only", action="append", metavar="CLASS", default=None,
                        help="build only the component with this class name (repeatable)")
    parser.add_argument("--embed-code", action="store_true",
                        help="carry the project's code in each FMU's resources (first on its "
                             "sys.path): the FMU then runs where numpy, numba and scipy are "
                             "installed, without this source tree")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from fmpy.validation import validate_fmu
    from tqdm import tqdm

    from models.fmu_adapter import build_fmu, fmu_names
    from models.fmu_catalog import SHIP_COMPONENTS
    from ridge_cli.main import CliError

    out_dir = Path(args.output)
    if out_dir.exists() and not out_dir.is_dir():
        raise CliError(f"-o/--output {str(out_dir)!r} exists and is not a directory")
    components = list(SHIP_COMPONENTS)
    if args.only:
        known = {fmu_names(path).model_identifier: path for path in components}
        unknown = sorted(set(args.only) - set(known))
        if unknown:
            raise CliError(f"--only {unknown[0]!r} is not a catalog component; known: {sorted(known)}")
        components = [known[name] for name in args.only]

    rows = []
    for component_path in tqdm(components, desc="building FMUs", unit="fmu",
                               disable=args.no_progress):
        name = fmu_names(component_path).model_identifier
        try:
            fmu_path = build_fmu(component_path, out_dir,
                                 embed_code=getattr(args, "embed_code", False))
        except Exception as exc:  # a failed build is a problem row, the others still build
            rows.append((name, "-", [f"build failed: {type(exc).__name__}: {exc}"]))
            continue
        rows.append((name, str(fmu_path), list(validate_fmu(str(fmu_path)))))

    width_name = max([len("name")] + [len(r[0]) for r in rows])
    width_path = max([len("path")] + [len(r[1]) for r in rows])
    print(f"{'name':<{width_name}}  {'path':<{width_path}}  problems")
    for name, path, problems in rows:
        print(f"{name:<{width_name}}  {path:<{width_path}}  {problems[0] if problems else 'none'}")
        for problem in problems[1:]:
            print(f"{'':<{width_name}}  {'':<{width_path}}  {problem}")
    n_bad = sum(1 for r in rows if r[2])
    print(f"{len(rows)} FMU(s), {n_bad} with problems")
    return 1 if n_bad else 0
