"""``edgs sim``: a whole request on a described scene, in simulation.

    edgs sim --scene scene.json --text "the red mug" --json out.json
    edgs sim --scene scene.json --say "give me the teapot"      # synthesised (espeak-ng), then heard by the ASR
    edgs sim --scene scene.json --audio request.wav --rrd sim.rrd

The scene JSON (``edgs_jax.files``; its objects built-in names or mesh
files) is loaded and simulated; its camera is rendered, then the request
runs as ``edgs grasp`` runs it (perception, RERE, plan, execution in the
simulated scene) and reports the same way (``status``,
``execution.success``, exit codes). The system sees only the rendered
frame, the camera and the arm: the scene's true objects reach the
simulation alone (and the speech grammar, which is the scene's vocabulary,
as in ``edgs demo``).

Sensor: the evaluation protocol's sensor model is on by default (the simulated
camera is ``sim.sensor``'s D435 model, the robot's pixels are masked from its
own model: ``pipeline.sensed``); ``--ideal-sensor`` plans on the renderer's
exact frame. The JSON says which (``sensor``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

def add_parser(subparsers) -> argparse.ArgumentParser:
    """Adds ``sim`` to the ``edgs`` sub-commands; returns its parser."""
    from edgs_jax.cli import _output_options, _planner_options

    p = subparsers.add_parser("sim", help="a request on a scene JSON, end to end in simulation",
                              description="A whole request on a described scene in simulation: render its camera, hear the "
                                          "request, perceive, plan, execute, report as edgs grasp does "
                                          "(scene JSON schema: edgs_jax.files).",
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog=__doc__.split("\n\n")[1])
    p.add_argument("--scene", required=True, metavar="JSON", help="the scene (objects: built-in names or mesh files)")
    req = p.add_mutually_exclusive_group(required=True)
    req.add_argument("--text", help="the request as text (no speech recognition)")
    req.add_argument("--say", metavar="TEXT", help="the request synthesised with espeak-ng, then recognised")
    req.add_argument("--audio", metavar="WAV", help="the request as a recording")
    p.add_argument("--ideal-sensor", action="store_true",
                   help="plan on the ideal rendering (default: the evaluation protocol's sensor model)")
    _planner_options(p)
    _output_options(p, record_default=False)
    p.set_defaults(func=main, mic=None)
    return p


def main(args, reporter) -> int:
    """Runs ``edgs sim`` with parsed arguments; returns the exit code."""
    from edgs_jax.cli import planner_config
    from edgs_jax.commands import _outputs, finish
    from edgs_jax.errors import InputError
    from edgs_jax.files import load_scene, scene_to_json
    from edgs_jax.pipeline import make_sim_robot, run_request

    config = planner_config(args)
    outputs = _outputs(args, "sim", record_default=False)
    if args.audio is not None and not Path(args.audio).is_file():
        raise InputError(f"--audio: no such file {args.audio!r}")
    scene, target = load_scene(args.scene, "--scene")
    reporter("scene", f"{args.scene}: {len(scene.objects)} objects ({', '.join(p.name for p in scene.objects)})")
    from edgs_jax.sim.sensor import D435

    robot = make_sim_robot(scene, config.max_penetration, sensor=None if args.ideal_sensor else D435,
                           sensor_seed=args.seed)
    try:
        sensor = "ideal (--ideal-sensor)" if args.ideal_sensor else f"D435 model (edgs_jax.sim.sensor, seed {args.seed})"
        reporter("sensor", sensor)
        audio = args.audio
        if args.say is not None:
            from edgs_jax.demo import demo_audio

            path, how = demo_audio(Path(args.out), args.say)
            reporter("voice", f"spoken request ({how}): {path}")
            audio = str(path)
        result = run_request(text=args.text, audio=audio, robot=robot, vocabulary="perceived",
                             target=target, mu=args.mu, material=args.material, config=config, seed=args.seed,
                             verify=args.verify, verify_world=args.verify_world, execute=True,
                             record_sim=bool(outputs["rrd"]), progress=reporter)
        extra = {"scene": scene_to_json(scene, result.target, base=Path(args.scene).resolve().parent),
                 "sensor": sensor}
        return finish(args, reporter, "sim", result, outputs, extra, robot, robot.T_world_base)
    finally:
        robot.close()
