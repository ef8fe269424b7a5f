"""The command-line options the closed-loop commands share: ``tether simulate``, ``run``,
``optimise``, ``sweep``, ``montecarlo`` and the bridge's own command line, ``tether-bridge``
(:mod:`tether_cli.bridge`). The one place with argparse for a run: :func:`add_run_arguments`
declares the options, :func:`config_from_args` hands them to :func:`cosim.config.config_from_options`
(the builder ``tether_sim.config`` calls too). The defaults shown and used are the parts' own:
the controller's (:data:`control.laws.DEFAULTS`, through :data:`cosim.config.CONTROLLER_DEFAULTS`)
and the run's (:data:`cosim.config.RUN_DEFAULTS`). :func:`add_live_arguments` /
:func:`live_options` are the live view's options (:class:`cosim.liveview.LiveOptions`).
"""
from __future__ import annotations

import argparse

from control import deployment as D
from control.laws import LAW_ALIASES, LAWS
from cosim.config import (CONTROLLER_DEFAULTS, DEFAULT_K1N, DEFAULT_K2N, DEPLOYMENT_K1N, DEPLOYMENT_K2N, ENGINES,
                          OPTION_NAMES, RUN_DEFAULTS, RunConfig, config_from_options)
from cosim.liveview import DEFAULT_RATE, LiveOptions
from fmu_tether import params as P


def add_run_arguments(p: argparse.ArgumentParser, scenario_positional: bool = True, plant_option: bool = True) -> None:
    """The options every closed-loop command shares (``plant_option``: ``--plant``, for the
    offline commands; the bridge always steps the FMU)."""
    ctrl, run, gain = CONTROLLER_DEFAULTS, RUN_DEFAULTS, CONTROLLER_DEFAULTS["gains"]
    if scenario_positional:
        p.add_argument("scenario", choices=sorted(P.SCENARIOS), help="the paper's case to run")
    p.add_argument("--t-end", type=float, default=run["t_end"], help="end time [s] (default: the scenario's horizon)")
    p.add_argument("--step", type=float, default=run["step"], help=f"communication step [s] (default {run['step']})")
    p.add_argument("--law", choices=LAWS + tuple(LAW_ALIASES), default=None,
                   help=f"winch control law (default: deployment for scenario deployment, else {ctrl['law']}; "
                        "off = passive, deprecated)")
    d = p.add_argument_group("deployment law (--law deployment; control/deployment.py)")
    d.add_argument("--L-target", type=float, help=f"target deployed length [m] (default {D.DEFAULTS['L_target']:g})")
    d.add_argument("--v-pay", type=float, help=f"pay-out rate [m/s] (default {D.DEFAULTS['v_pay']:g})")
    d.add_argument("--a-stop", type=float, help=f"deceleration of the stop [m/s^2] (default {D.DEFAULTS['a_stop']:g})")
    d.add_argument("--stages", metavar="YAML",
                   help="deployment law stages, a YAML/JSON list, e.g. '[{payout: 3500, v_pay: 2}, {hold: 240}, "
                        "{payout: 30000, v_pay: 8}]' ({table: [[t, L], ...]} follows a table, t from the stage's "
                        "start); default: the scenario's, or the single stage --L-target/--v-pay/--a-stop")
    d.add_argument("--cut-tether", choices=("true", "false"), default=None,
                   help="cut the tether at the deployer after the release (default: the scenario's)")
    d.add_argument("--deploy-params", metavar="YAML",
                   help="deployment law parameters from a ROS parameter file (tether_controller: "
                        "ros__parameters: profile_t, profile_L, L_target, ...)")
    g = p.add_argument_group(f"gains (absolute, or normalised as in the paper; default (k1/c1, k2/d1) = "
                             f"({DEFAULT_K1N:g}, {DEFAULT_K2N:g}), for law deployment "
                             f"({DEPLOYMENT_K1N:g}, {DEPLOYMENT_K2N:g}) at L_target)")
    g.add_argument("--k1", type=float, help="longitudinal stiffness gain k1 [N/m]")
    g.add_argument("--k2", type=float, help="longitudinal damping gain k2 [N s/m]")
    g.add_argument("--k1n", type=float, help="k1/c1 (c1 = EA_T/l0); paper optimum -0.275")
    g.add_argument("--k2n", type=float, help="k2/d1 (d1 = D_T/l0); paper optimum 101.08")
    g.add_argument("--k3", type=float, default=gain["k3"], help="lateral gain on theta [N/rad]")
    g.add_argument("--k4", type=float, default=gain["k4"], help="lateral gain on dtheta [N s/rad]")
    g.add_argument("--ks", type=float, default=gain["ks"], help="nonlinear gain on theta^2 [N/rad^2]")
    p.add_argument("--tau", type=float, default=ctrl["tau"],
                   help=f"PT1 sensor filter time constant [s] (default {ctrl['tau']:g})")
    p.add_argument("--f-min", type=float, default=ctrl["f_min"], help="winch force lower limit [N]")
    p.add_argument("--f-max", type=float, default=ctrl["f_max"], help="winch force upper limit [N]")
    p.add_argument("--release-rule", choices=("never", "time", "vertical"), default=ctrl["release_rule"],
                   help="the controller's release rule (default: the scenario's release_rule; the FMU's own "
                        "rule is off in closed-loop runs)")
    p.add_argument("--release-time", type=float, default=ctrl["release_time"],
                   help="release time [s] of --release-rule time (default: the scenario's release_time)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a plant parameter (repeatable), e.g. --set D_T=0 --set M_P=200")
    p.add_argument("--n", type=int, default=None, help="beads (default: the scenario's, 20 or 50)")
    p.add_argument("--beads-every", type=int, default=run["beads_every"],
                   help=f"record /tether/beads every N steps (default {run['beads_every']})")
    p.add_argument("--fmu", default=None, help="TetherPlant.fmu to use (default: built on demand for --n)")
    if plant_option:
        p.add_argument("--plant", dest="engine", choices=ENGINES, default=None,
                       help="what runs the plant: model = the FMU's model in this process (bit for bit the "
                            "FMU's outputs, ~1.7x faster on long runs), fmu = TetherPlant.fmu through fmpy "
                            "(default: fmu with --fmu, else model)")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """Build and validate a RunConfig from parsed arguments (:func:`add_run_arguments`; ValueError
    on bad input): :func:`cosim.config.config_from_options` of the options parsed."""
    return config_from_options(**{k: getattr(args, k) for k in OPTION_NAMES if hasattr(args, k)})


def add_live_arguments(p: argparse.ArgumentParser, *, replay: bool = False) -> None:
    """``--live [HOST:PORT]``, ``--pace X``, ``--live-rate HZ``, ``--start-paused``."""
    g = p.add_argument_group("live view (Foxglove WebSocket; docs/visualisation.md)")
    if replay:
        g.add_argument("--live", nargs="?", const="127.0.0.1:8765", default="127.0.0.1:8765", metavar="HOST:PORT",
                       help="serve the replay on ws://HOST:PORT (default 127.0.0.1:8765; port 0 = a free one)")
        g.add_argument("--pace", type=float, default=1.0, metavar="X",
                       help="replay at X times real time (default 1)")
    else:
        g.add_argument("--live", nargs="?", const="127.0.0.1:8765", default=None, metavar="HOST:PORT",
                       help="stream the run to Foxglove on ws://HOST:PORT (default 127.0.0.1:8765 when "
                            "given without an address; port 0 = a free one, printed)")
        g.add_argument("--pace", type=float, default=None, metavar="X",
                       help="run at X times real time (default: as fast as it goes)")
    g.add_argument("--live-rate", type=float, default=DEFAULT_RATE, metavar="HZ",
                   help=f"display rate of the live view in Hz of wall time (default {DEFAULT_RATE:g})")
    g.add_argument("--start-paused", action="store_true",
                   help="hold at the first sample until a client calls the service resume")


def live_options(args: argparse.Namespace) -> LiveOptions:
    """LiveOptions from parsed :func:`add_live_arguments` (ValueError if invalid)."""
    return LiveOptions(live=args.live, pace=args.pace, rate=args.live_rate,
                       start_paused=args.start_paused).check()
