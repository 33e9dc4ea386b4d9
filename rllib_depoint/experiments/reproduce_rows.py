"""``depoint reproduce``'s row catalogue: every Table I row, the Fig. 4 ablation and the beyond-the-paper
rows, with their scenarios, policies, networks and budgets (``reproduce.py`` trains and evaluates them,
``reproduce_results.py`` turns their evaluations into the tables).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..env.config import SETTINGS
from ..resources import resolve


def _scenario_file(name: str) -> str:
    return str(resolve(name, "scenario"))  # the checkout's env/ or the installed package's copy


def _policy_file(name: str) -> str:
    return str(resolve(name, "policy"))


@dataclass(frozen=True)
class Row:
    key: str
    condition: str
    env: str
    policy: str | None  # None: static sensors
    n_uavs: int
    paper_mean: float
    paper_min: float
    paper_max: float
    steps: int = 25_000  # full budget per seed, sized so all rows x 3 seeds fit ~2.5 h on 2 cores
    quick_steps: int = 6_000
    overrides: dict = field(default_factory=dict)  # policy YAML fields (dotted)
    env_overrides: dict = field(default_factory=dict)  # scenario YAML fields (dotted), over the setting
    #: the row's measurement-system setting; None: the command's --setting (default: the project's)
    setting: str | None = None
    #: evaluate on this scenario's beyond-the-paper physics (its uav, track, motion) instead of the
    #: trained one's (``evaluate_policy(physics_from=...)``); None: the trained scenario
    eval_env: str | None = None
    #: where the policy's UAVs start in the evaluation (``evaluate_policy(start=...)``): random (the paper's)
    #: or formation (where the classical controllers start)
    start: str = "random"


#: This project's setting for the Table I rows (docs/results/README.md says why): actions place each UAV
#: relative to the Kalman tracker's prediction, and the policy's GRU refines the tracker's estimate.  The
#: paper's own setting (step actions, GRU on raw powers) is kept for the Fig. 4 ablation rows.
PROJECT_SETTING = SETTINGS["project"]
PAPER_SETTING = SETTINGS["paper"]


#: The Table I rows' networks and budgets (tune/network.yaml, docs/results/sweeps.md): every network the
#: sweep tried measured the 1D dish within 0.0237-0.0247 deg on its validation episodes (the GRU refines a
#: Kalman tracker that is near the floor already), and 64-64 with a 32-unit GRU costs 6.3 s of CPU per 1000
#: env steps against 16.2 s for Fujimoto's 256-256 (benchmarks/bench_net_sizes.py): the reproduction trains
#: the small nets, 12k env steps in 1D and 15k in 2D (the sweep's trials reached their validation level
#: within 8k-20k), so that all rows x 3 seeds fit about an hour on 2 cores.
#: Since 2026-12-25 (issue 20) they also take a quarter TD3 update per env step with 4 envs per EnvRunner
#: (1.9-2.2x the training env steps/s), and the 1D rows twice the env steps in about the old wall time:
#: paired on the gates' 200 validation episodes against 1.0 update / 1 env at the old budgets
#: (docs/results/defaults_validation.md), 2D 2 UAVs -0.015 +- 0.005 deg (3 seeds, 15k steps), 1D ULA
#: -0.0008 +- 0.0003 deg (3 seeds, 24k against 12k); 2D 2 UAVs calibrated +0.036 +- 0.015 (seeds 0-1, 15k):
#: that row keeps the old setting (below); the rows whose gate keeps the Kalman controller do not depend on
#: the training
NETS = {"td3.hidden": [64, 64], "estimator.hidden": 32, "td3.updates_per_env_step": 0.25,
        "env_runners.num_envs_per_env_runner": 4}
STEPS_1D, STEPS_2D = 24_000, 15_000
#: the setting before 2026-12-25, for a row where the faster one did not hold up on validation
OLD_TD3_SETTING = {"td3.updates_per_env_step": 1.0, "env_runners.num_envs_per_env_runner": 1}
#: Fig. 4 (the paper's setting, where the policy must learn to track and the GRU to measure from raw powers)
#: keeps round 1's budget and Fujimoto's nets: the sweep that found the small nets as accurate ran in the
#: project's setting only, and round 4 trained Fig. 4 with them for 30k steps: the GRU did not learn
#: (0.29 deg over 3 seeds against round 1's 0.047 deg; docs/results/README.md)
STEPS_FIG4 = 40_000
#: ... and Fujimoto's TD3 as round 1 trained it, pinned so that the shipped defaults (policies/*.yaml) can
#: change without moving Fig. 4: 256-256 nets, the 64-unit GRU, one update per env step, one env per runner
FIG4_PINS = {"td3.hidden": [256, 256], "estimator.hidden": 64, "td3.updates_per_env_step": 1.0,
             "env_runners.num_envs_per_env_runner": 1}
#: ``--quick``: validation episodes per candidate of the actor gate (the policy YAMLs' 200 otherwise)
QUICK_GATE_EPISODES = 20


def _t1(key, condition, env, policy, n_uavs, paper_mean, paper_min, paper_max, steps=STEPS_2D, overrides=None,
        **kw) -> Row:
    return Row(key, condition, env, policy, n_uavs, paper_mean, paper_min, paper_max, steps,
               overrides={**NETS, **(overrides or {})} if policy else {}, **kw)


TABLE1 = [
    _t1("1d_uav_parabolic", "1D UAVs, Parabolic", "parabolic_1d", "centralized", 2, 0.039, 0.036, 0.124, STEPS_1D),
    _t1("1d_static_parabolic", "1D Static Parabolic", "parabolic_1d", None, 2, 0.054, 0.0459, 0.059),
    _t1("1d_uav_ula", "1D UAVs ULA", "ula_1d", "centralized", 2, 0.060, 0.029, 0.164, STEPS_1D),
    _t1("1d_static_ula", "1D Static ULA", "ula_1d", None, 2, 0.108, 0.048, 0.426),
    _t1("2d_2uav_rate", "2D 2UAVs (Δθ)", "parabolic_2d", "centralized", 2, 0.373, 0.204, 0.684),
    # the same row with a calibrated reference level (estimator.gain_offset): with an unknown level, 2 powers
    # cannot fix a 2D de-pointing in one step (3 unknowns), a calibrated level makes the step determined
    # (it keeps one update per env step with 1 env: the faster setting measured +0.036 +- 0.015 deg worse on its
    # validation episodes over seeds 0-1, within its seed spread of 0.041 but worse on both; defaults_validation.md)
    _t1("2d_2uav_rate_cal", "2D 2UAVs (Δθ), calibrated level", "parabolic_2d", "centralized", 2, 0.373, 0.204,
        0.684, env_overrides={"estimator.gain_offset": "calibrated"}, overrides=OLD_TD3_SETTING),
    _t1("2d_3uav_rate", "2D 3UAVs (Δθ)", "parabolic_2d", "centralized", 3, 0.057, 0.047, 0.377),
    _t1("2d_3uav_norate", "2D 3UAVs (no Δθ)", "parabolic_2d", "centralized", 3, 0.069, 0.049, 0.176,
        overrides={"estimator.use_rate": False}),
    _t1("2d_4uav_rate", "2D 4UAVs (Δθ)", "parabolic_2d", "centralized", 4, 0.588, 0.468, 0.737),
    _t1("2d_3uav_dec", "2D 3UAVs Dec* (Δθ)", "parabolic_2d", "ctde_joint", 3, 0.105, 0.092, 0.213),
    _t1("2d_4uav_dec", "2D 4UAVs Dec* (Δθ)", "parabolic_2d", "ctde_joint", 4, 0.071, 0.065, 0.149),
    _t1("2d_4uav_dec_local", "2D 4UAVs Dec* (Δθ, ŝi)", "parabolic_2d", "ctde_local", 4, 0.060, 0.049, 0.115),
    # Fig. 4's ablation (not a Table I row in the paper), in the paper's own setting: the 1D dish with
    # and without the GRU estimator
    Row("1d_uav_parabolic_paper", "1D UAVs, Parabolic, paper setting (Fig. 4)", "parabolic_1d", "centralized",
        2, 0.039, 0.036, 0.124, STEPS_FIG4, overrides=FIG4_PINS, setting="paper"),
    Row("1d_uav_parabolic_nogru", "1D UAVs, Parabolic, paper setting, no GRU (Fig. 4)", "parabolic_1d",
        "centralized", 2, float("nan"), float("nan"), float("nan"), STEPS_FIG4, overrides={**FIG4_PINS, "estimator.kind": "none"},
        setting="paper"),
]
ROWS = {r.key: r for r in TABLE1}

#: The second table (issue 10, docs/results/beyond_paper.md): the scenarios beyond the paper, each trained
#: in the project setting and evaluated beside static sensors, the follow and Kalman controllers (flying
#: under the same UAV limits) and the CRB; plus the Table I 1D dish policy, trained on the paper's perfect
#: control, evaluated with real UAVs.  No paper figures: the paper leaves these cases as future work.
_NAN = float("nan")
#: the Bayes filter on the raw powers and its scan as the 2-UAV 2D row's tracker and base formation, with the
#: parameters tuned on validation episodes (docs/results/trackers/tracker_params_2d_2uav.json, bayes_scan: q x4,
#: one level per episode, 4000 particles, 0.2 rad per step at 3x the CRB pair's radius)
BAYES_SCAN_BASE = {"observation.tracker": "bayes_powers", "observation.bayes_powers.q_scale": 4.0,
                   "observation.bayes_powers.level_memory": 1.0, "observation.bayes_powers.n_particles": 4000,
                   "action.base_rotation_deg_per_step": 11.459, "action.base_radius_scale": 3.0}
BAYES_SCAN_GATE = {"residual_gate.episodes": 30, "residual_gate.scales": [0.0, 1.0]}
BEYOND = [
    Row("leo_550_dish", "LEO 550 km zenith pass, 2D dish, 3 UAVs at 200 m", "leo_550_dish", "centralized", 3,
        _NAN, _NAN, _NAN, 15_000),
    Row("esa_scan_2d", "ESA 24x24 scanned -50..+50 deg, 3 UAVs at 50 m", "esa_scan_2d", "centralized", 3,
        _NAN, _NAN, _NAN, 15_000),
    Row("real_uav_1d", "Real UAVs (limits, RTK, gusts, 1 m), 1D dish, retrained", "real_uav_1d", "centralized", 2,
        _NAN, _NAN, _NAN, 15_000),
    Row("real_uav_1d_perfect", "Real UAVs, 1D dish: policy trained on perfect control", "parabolic_1d",
        "centralized", 2, _NAN, _NAN, _NAN, 15_000, eval_env="real_uav_1d"),
    Row("ship_2d", "Ship, sea state 5, 2D dish, 3 UAVs", "ship_2d", "centralized", 3, _NAN, _NAN, _NAN, 15_000),
    Row("land_1d", "Land vehicle (turns, bumps), 1D dish", "land_1d", "centralized", 2, _NAN, _NAN, _NAN, 15_000),
    # Table I's 2D 2-UAV row with the Bayes filter on the raw powers as the policy's tracker and the conical scan
    # as its residual's base (issue 19): BAYES_SCAN_BASE, the Table I nets; the gate on 30 validation
    # episodes per candidate (the filter's ~4-6 ms per env step makes 200 x 3 scales x 2 starts hours)
    Row("2d_2uav_bscan", "2D dish, 2 UAVs, unknown level: policy on the Bayes filter, scanning base", "parabolic_2d",
        "centralized", 2, _NAN, _NAN, _NAN, STEPS_2D, overrides={**NETS, **BAYES_SCAN_GATE},
        env_overrides=BAYES_SCAN_BASE),
]
#: every condition of the beyond table starts in the CRB formation around the commanded direction: a real test
#: forms up before the pass, and speed-limited UAVs on a moving track take much of an episode to acquire
#: from the paper's random starts (the policies still train from them)
BEYOND = [replace(r, start="formation") for r in BEYOND]
BEYOND_ROWS = {r.key: r for r in BEYOND}
#: --table: the row list, and the file stem its table is written to
TABLES = {"table1": (ROWS, "table1"), "beyond": (BEYOND_ROWS, "beyond_paper")}


#: the second evaluation of a random-start row: the policy (and its zero residual) from the classical
#: controllers' formation start, with the run's formation-start gate; the Kalman controller starts there
#: in ``eval/`` already, on the same test episodes
FORMATION_EVAL = "eval_formation"


def run_name(key: str, seed: int) -> str:
    """A row's run folder name under ``--runs``: ``<row key>_s<seed>`` (``parse_run_name`` reads it back)."""
    return f"{key}_s{int(seed)}"


def parse_run_name(name: str) -> tuple[str, int]:
    """(row key, seed) of a run folder name made by ``run_name``; ``ValueError`` for any other name."""
    key, sep, seed = name.rpartition("_s")
    if not (sep and key and seed.isdigit()):
        raise ValueError(f"run folder {name!r}: allowed <row key>_s<seed>, e.g. {run_name('2d_2uav_rate', 0)!r}")
    return key, int(seed)
