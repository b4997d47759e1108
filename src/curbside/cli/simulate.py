"""``curbside simulate PLATFORM --seed N --out DIR [--length M] [--frames N] [--sensor hdl64]``.

PLATFORM is ``ride`` (VLP-16 on a bicycle, seed paper 000; ``--sensor hdl64``: a Velodyne HDL-64E
S2 on a car, KITTI-like), ``als`` (airborne, AHN-like),
``phone`` (handheld LiDAR) or ``uav`` (LiDAR at 50 m, seed paper 003). Every platform scans the
same kind of generated street (``--street-*`` options fix its parameters; unset ones are drawn
from the seed) and writes its files and a README.md into DIR.
"""
from __future__ import annotations

from .args import add_max_memory, apply_max_memory, positive, seed, emit_summary

PLATFORMS = ("ride", "als", "phone", "uav")
SENSOR_HELP = ("ride's laser scanner: vlp16 (Velodyne VLP-16 on a bicycle, default) or hdl64 (Velodyne HDL-64E S2 "
               "on a car roof, KITTI-like: 64 lasers +2.0..-24.9 deg, 1.73 m high, right traffic lane, 6-12 m/s, "
               "0.17 deg azimuth steps, 120 m range); the RideParams options below override either's defaults")
MAX_LENGTH = 20_000.0  # m of street; the memory a platform's run needs is estimated on top of this


def add_parser(sub) -> None:
    """Add ``curbside simulate``'s parser (its options and help) to the subparsers ``sub``.

    Parameters
    ----------
    sub : argparse subparsers action
        ``curbside``'s subcommands.
    """
    from .. import params
    from ..simulate.params import RideParams, StreetParams  # the light module: no numba at parser build

    parser = sub.add_parser("simulate", help="simulate a street and scan it (bicycle VLP-16, car HDL-64E, ALS, phone, UAV)",
                            description=__doc__.split("\n\n")[1] if __doc__ else None)
    parser.add_argument("platform", choices=PLATFORMS, help="which sensor platform scans the street")
    parser.add_argument("--seed", type=seed, default=0, help="random seed of street and sensor (default 0)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--length", type=float, default=None,
                        help="street length, m (default 200, or what --frames needs for a ride; the phone walks 20 m of it)")
    parser.add_argument("--frames", type=positive, default=None,
                        help="number of frames (ride: laser head rotations; default: ride the whole street)")
    parser.add_argument("--sensor", default="vlp16", help=SENSOR_HELP)
    add_max_memory(parser)
    # only the options given enter the namespace, so --sensor hdl64 keeps the car's own defaults
    params.add_arguments(parser, RideParams, only_given=True)
    params.add_arguments(parser, StreetParams, prefix="street_")
    parser.set_defaults(run=run)


def platform_module(platform: str):
    """The module of an airborne / phone / UAV platform, or a clear error when it is not installed.

    Parameters
    ----------
    platform : str
        One of PLATFORMS.

    Returns
    -------
    module
        ParameterError where the platform is unknown or its module is not installed.
    """
    import importlib

    from ..errors import ParameterError

    if platform not in PLATFORMS:
        raise ParameterError(f"unknown platform {platform!r}; choose one of {', '.join(PLATFORMS)}")
    try:
        return importlib.import_module(f"curbside.simulate.{platform}")
    except ModuleNotFoundError as exc:
        if exc.name == f"curbside.simulate.{platform}":
            raise ParameterError(f"platform {platform!r} is not available in this installation "
                                 f"(no module curbside.simulate.{platform}); available: ride") from None
        raise


def ride_length(frames: int, params) -> float:
    """Street length that fits a ride of ``frames`` frames at the fastest speed, with room at both ends.

    Parameters
    ----------
    frames : int
        Frames of the ride.
    params : RideParams or DriveParams
        The platform: its start station, fastest speed and frame rate; its ``tail_as_start``
        says how much street lies ahead of the last frame: 15 m (the bicycle's VLP-16, as ever),
        or as much as behind the first frame and 10 m more, at least 15 m (the car's HDL-64E).

    Returns
    -------
    float
        Street length, m (at least 40).
    """
    tail = max(15.0, params.start_station + 10.0) if params.tail_as_start else 15.0
    return max(40.0, params.start_station + frames * params.speed_max / params.frame_rate + tail)


def run(args) -> int:
    """Run ``curbside simulate`` with the parsed ``args``; returns the exit status.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        Exit status.
    """
    from pathlib import Path

    from ..errors import InputFileError
    from ..io.registry import check_folder_writable, output_folder

    apply_max_memory(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputFileError(f"{out}: is a file; --out is the folder the simulated files go into: give a folder name")
    check_folder_writable(out)
    # every file of the simulation (frames, truth, README) appears, or none; one run at a time into DIR
    with output_folder(out):
        return _simulate(args, out)


def _simulate(args, out) -> int:
    import inspect
    import time

    from .. import params
    from ..errors import ParameterError
    from ..simulate.params import StreetParams, sensor_params
    from ..simulate.ride import simulate_ride
    from ..simulate.scene import generate_street

    if args.frames is not None and args.frames < 1:
        raise ParameterError(f"--frames must be at least 1; got {args.frames}")
    if args.length is not None and not 10 <= args.length <= MAX_LENGTH:
        raise ParameterError(f"--length {args.length:g} is out of range: use 10 to {MAX_LENGTH:g} m "
                             "(simulate a longer street as several seeds)")
    if args.platform != "ride" and args.sensor != "vlp16":
        raise ParameterError(f"--sensor {args.sensor} applies to the ride only; {args.platform} has its own scanner: drop --sensor")
    ride_params = params.from_args(sensor_params(args.sensor), args)
    street_params = params.from_args(StreetParams, args, prefix="street_")
    t0 = time.perf_counter()
    if args.platform == "ride":
        length = args.length if args.length is not None else (
            ride_length(args.frames, ride_params) if args.frames is not None else 200.0)
        scene = generate_street(args.seed, length, street_params)
        ride = simulate_ride(scene, args.seed, ride_params, n_frames=args.frames)
        ride.write(out)
        lines = ride.summary()
    else:
        module = platform_module(args.platform)
        scene = generate_street(args.seed, args.length if args.length is not None else 200.0, street_params)
        simulate = getattr(module, f"simulate_{args.platform}", None)
        if simulate is None:
            raise ParameterError(f"platform {args.platform!r} is not available: curbside.simulate.{args.platform} "
                                 f"has no simulate_{args.platform}()")
        accepted = inspect.signature(simulate).parameters
        kwargs = {}
        for name in ("frames", "n_frames"):
            if name in accepted and args.frames is not None:
                kwargs[name] = args.frames
        result = simulate(scene, args.seed, **kwargs)
        result.write(out)
        lines = list(result.summary()) if hasattr(result, "summary") else []
    seconds = time.perf_counter() - t0
    text = (f"curbside simulate {args.platform}: seed {args.seed}, street {scene.length:.0f} m -> {out}/ "
            f"({seconds:.1f} s)")
    emit_summary(args, {"platform": args.platform, "seed": args.seed, "street_length_m": float(scene.length),
                        "out": str(out), "seconds": round(seconds, 3), "summary": lines},
                 "\n".join([text] + [f"  {line}" for line in lines]))
    return 0
