"""Impacts on a human body with the detector and the reaction in the loop.

An impact (`sample_impacts`) is a stretch of the paper's random point-to-point
motion (`vsadyn.sim.motion`) at whose instant ``t_c`` a point of one link,
moving at least ``min_speed`` along the link's normal, meets a body region
(`vsadyn.sim.body`): the body stands where the reference puts that point at
``t_c``, on the side the link moves to, and the arm's own tracking decides
when it touches (the contact start is measured, never assumed). Everything is drawn
from the impact's own seed, so the same impacts are replayed at every
stiffness level, body region, detector and reaction.

`ImpactSimulator` integrates a batch of impacts in closed loop: the plant of
`vsadyn.sim.simulator` (`PlantDynamics`: links, series springs, motors,
friction) with the body's force, fixed-step RK4 at ``impact.rate``, the
gain-scheduled PID at 1 kHz, the robot's sensors (quantised encoders, causal
velocity estimates, the torque report with seeded white noise) and, from a
run's reaction sample on, a reaction of `vsadyn.sim.reactions`.

Because every detector is causal, the closed loop equals the open loop until
the alarm. `ImpactSimulator.run` therefore has three uses:

- ``run()``: the open loop (reaction ``none``), saving the state of every sample;
- ``run(..., streams=...)``: the true in-loop run, a detector stream stepped on
  every sample and the evaluation's causal filter and alarm
  (`vsadyn.metrics.AlarmFilter`) on its decisions; armed at the true contact
  start, the first alarm that starts there or later starts the reaction
  ``latency`` later;
- ``run(..., react_at=..., branch=open_loop)``: each run continued from the
  open loop's saved state at its reaction sample (bit-identical to the in-loop
  run; what the safety study uses, as a detector's alarms come from its batch
  ``predict`` on the open-loop recording, `ImpactSimulator.first_alarms`).

The laws are those of the closed-loop simulator: the PID's command is
`vsadyn.sim.controller.pid_torque`, the reactions' `vsadyn.sim.reactions`,
the body's force `vsadyn.sim.body.link_contact` and `BodyRegion.force`, and
each period is integrated by `vsadyn.sim.integrator.rk4_step` on the arm's and
the body's states together, the arm's right-hand side being the compiled
plant's. The loop itself is compiled too (`vsadyn.sim.compiled.impact_loop`:
every run of a batch in one call, no Python work per control period; with
``streams``, one call per recorded sample and the detectors stepped between),
those laws' expressions repeated operation for operation.
``run(..., reference=True)`` keeps the Python loop that calls them, one batched
NumPy step per period, as the reference the tests compare against: the two
are equal bit for bit, except where a reaction's command holds the nominal
model's gravity (``stop``, ``reflex``, ``zero_g``), which the Python loop takes
through NumPy's matrix-vector product (BLAS, with fused multiply-adds on some
rows) and the compiled one through a product and a sum; those runs agree
within that rounding as it grows through the loop.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__, twolink
from ..errors import ConfigError, DimensionError
from ..metrics import RESET_S, AlarmFilter, alarm_starts, cf_samples, filtered_runs, reset_samples, runs_from_decision
from ..model import ArmModel
from ..recording import N_LEVELS, Recording, Sample
from . import compiled
from .arm import nominal_arm, true_arm
from .body import BodyRegion, contact_jacobian, contact_point, link_contact, link_normal
from .config import full_config, merge_config
from .contact import switch_label
from .controller import GainScheduledPID, pid_torque, saturate
from .effects import smoothstep
from .integrator import rk4_step
from .motion import point_to_point_reference
from .reactions import MODES, Reaction, parse_reaction, retract_torque, stop_torque, zero_g_torque
from .sensors import VelocityEstimator, encoder_resolution, quantise, reported_joint_torque, velocity_alpha, white_noise
from .simulator import PlantDynamics, effect_constants, plant_constants, rhs_flags

#: the robot's readings of an `ImpactRun` (``readings``), in the order of the compiled loop's traces
_READINGS = ("q", "theta", "dq", "dtheta", "q_ref", "dq_ref", "ddq_ref")

__all__ = ["SAFETY_DEFAULTS", "ImpactRun", "ImpactSetup", "ImpactSimulator", "safety_config", "sample_impacts"]

#: the safety study's assumptions (merged like the simulator's configuration: unknown keys are refused)
SAFETY_DEFAULTS: dict[str, Any] = {
    "impact": {
        "approach": 1.0,  # recorded before the contact instant (the detectors' history) [s]
        "after": 0.5,  # recorded after it [s]
        "motion": 8.0,  # length of the random motion an impact is drawn from [s]
        "min_speed": 0.2,  # normal speed of the contact point at the contact, at least [m/s]
        "point": [0.5, 0.95],  # contact point along the link, fraction of its length, uniform
        "links": [0, 1],  # links that may hit (0: link 1, 1: link 2), uniform
        "rate": 4000.0,  # RK4 rate [Hz] (the body's spring is stiffer than the arm's)
    },
    "reaction": {
        "latency": 0.002,  # from the alarm's sample to the first reacting command [s] (>= one period)
        "reflex_torque": [6.0, 4.0],  # T_r of the reflex, per joint [N m]
        "reflex_time": 0.15,  # how long the reflex pushes back before it stops [s]
    },
    "body": {
        "alpha": 0.2,  # Hunt-Crossley damping of the skin [s/m] (ISO/TS 15066 gives none: an assumption)
        "link_thickness": 0.06,  # the links are bars this thick [m] (more than any region's compression here)
    },
}


def safety_config(overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """`SAFETY_DEFAULTS` with ``overrides`` merged in (unknown keys raise `ConfigError`).

    Parameters
    ----------
    overrides : mapping, optional
        Entries to change.

    Returns
    -------
    dict
    """
    base = copy.deepcopy(SAFETY_DEFAULTS)
    out = base if overrides is None else merge_config(base, overrides)
    imp, rea = out["impact"], out["reaction"]
    for key in ("approach", "after", "motion", "min_speed", "rate"):
        if not imp[key] > 0:
            raise ConfigError(f"safety config impact.{key}: expected > 0, got {imp[key]!r}")
    if not imp["motion"] > imp["approach"] + imp["after"]:
        raise ConfigError("safety config impact.motion: expected longer than approach + after")
    if not (0 < imp["point"][0] <= imp["point"][1] <= 1):
        raise ConfigError(f"safety config impact.point: expected 0 < lo <= hi <= 1, got {imp['point']}")
    if not imp["links"] or any(k not in (0, 1) for k in imp["links"]):
        raise ConfigError(f"safety config impact.links: expected a subset of [0, 1], got {imp['links']}")
    if not out["body"]["link_thickness"] > 0:
        raise ConfigError(f"safety config body.link_thickness: expected > 0, got {out['body']['link_thickness']!r}")
    if not (rea["latency"] >= 0 and rea["reflex_time"] >= 0):
        raise ConfigError("safety config reaction: expected latency >= 0 and reflex_time >= 0")
    return out


@dataclass(frozen=True)
class ImpactSetup:
    """One impact, as drawn by `sample_impacts` (everything but the level and the body region).

    ``k_contact`` is the sample (counted from the start of the simulated run,
    warm-up included) at which the contact point reaches the body's surface;
    ``direction`` (+1 / -1) says on which side of the link it hits (+1 along the
    link's left normal); ``speed`` is the reference's normal speed there [m/s].
    The reference arrays have shape (N + 1, 2) on the run's grid.
    """

    index: int
    seed: int
    link: int
    point: float
    direction: int
    speed: float
    k_contact: int
    n_warmup: int
    q_r: np.ndarray = field(repr=False, compare=False)
    dq_r: np.ndarray = field(repr=False, compare=False)
    ddq_r: np.ndarray = field(repr=False, compare=False)
    noise_seed: int = 0

    @property
    def n_samples(self) -> int:
        """Samples of the run, warm-up included."""
        return int(self.q_r.shape[0]) - 1

    def describe(self) -> dict[str, Any]:
        return {"index": self.index, "seed": self.seed, "link": self.link, "point": self.point,
                "direction": self.direction, "speed": self.speed, "k_contact": self.k_contact}


def sample_impacts(seed: int, n: int, config: Mapping[str, Any] | None = None,
                   safety: Mapping[str, Any] | None = None) -> list[ImpactSetup]:
    """``n`` seeded impacts from the paper's point-to-point motions (see the module docstring).

    Impact ``i`` draws from ``SeedSequence(seed).spawn(n)[i]``: its motion, its
    link, point and contact instant (uniform over the instants where the
    point's normal speed is at least ``min_speed`` and the point has stayed
    behind the surface over the approach), and its sensor noise.

    Parameters
    ----------
    seed : int
        Entropy of the impacts.
    n : int
        How many.
    config : mapping, optional
        Overrides of the simulator's configuration.
    safety : mapping, optional
        Overrides of the safety study's configuration (`safety_config`).

    Returns
    -------
    list of ImpactSetup
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"impacts: expected a positive number, got {n!r}")
    cfg = full_config(config)
    sc = safety_config(safety)
    imp = sc["impact"]
    fs = float(cfg["controller"]["rate"])
    nominal = nominal_arm(cfg)
    p = twolink.TwoLinkParams.from_model(nominal)
    lengths = p.link_lengths
    n_w = round(float(cfg["sim"]["warmup"]) * fs)
    n_app = round(float(imp["approach"]) * fs)
    n_aft = round(float(imp["after"]) * fs)
    links = tuple(int(k) for k in imp["links"])
    out = []
    for i, ss in enumerate(np.random.SeedSequence(int(seed)).spawn(int(n))):
        s_motion, s_pick, s_noise = ss.spawn(3)
        rng_m, rng = np.random.default_rng(s_motion), np.random.default_rng(s_pick)
        for _attempt in range(100):
            ref = point_to_point_reference(rng_m, float(imp["motion"]), fs, lengths[0], lengths[1], cfg["motion"])
            link = links[int(rng.integers(len(links)))]
            s = float(rng.uniform(*imp["point"])) * lengths[link]
            q = ref.q.T
            lk = np.full(q.shape[1], link)
            pos = contact_point(q, lk, s, p.a)
            vel = np.einsum("xjn,jn->xn", contact_jacobian(q, lk, s, p.a), ref.dq.T)
            nrm = link_normal(q, lk)
            v_n = np.sum(nrm * vel, axis=0)
            lo, hi = n_w + n_app, q.shape[1] - n_aft - 2
            cand = np.flatnonzero(np.abs(v_n[lo:hi]) >= float(imp["min_speed"])) + lo
            rng.shuffle(cand)
            pick = None
            for k in cand[:50]:
                win = slice(k - n_app - n_w, k)  # the body (at the point's place at k) untouched before k
                m = k - win.start
                body = np.repeat(pos[:, k:k + 1], m, axis=1)
                pen, *_ = link_contact(q[:, win], ref.dq.T[:, win], lk[:m], np.full(m, np.sign(v_n[k])), body,
                                       np.zeros_like(body), p.a, lengths, float(sc["body"]["link_thickness"]))
                if np.all(pen < 0):
                    pick = int(k)
                    break
            if pick is not None:
                break
        else:
            raise ConfigError(f"impacts: no contact instant found in 100 motions of impact {i}; "
                              "expected a min_speed the motions reach")
        a, b = pick - n_app - n_w, pick + n_aft + 1
        out.append(ImpactSetup(
            index=i, seed=int(seed), link=link, point=s, direction=int(np.sign(v_n[pick])),
            speed=float(abs(v_n[pick])), k_contact=n_app + n_w, n_warmup=n_w,
            q_r=ref.q[a:b].copy(), dq_r=ref.dq[a:b].copy(), ddq_r=ref.ddq[a:b].copy(),
            noise_seed=int(s_noise.generate_state(1, np.uint64)[0] >> np.uint64(1))))
    return out


@dataclass
class ImpactRun:
    """What `ImpactSimulator.run` returns; per-sample arrays of shape (N, B) or (N, 2, B), warm-up included.

    ``force`` is the body's force at each sample and ``force_peak`` the largest
    one the integrator met in the period from that sample to the next;
    ``tau_ext`` its generalised torque on the links, ``contact_point`` where on
    the link it acts (0 out of contact);
    ``body_energy`` the energy stored in the body; ``energy`` the robot's
    mechanical energy plus the body's, ``motor_work`` the motor's work since
    the run began (both only with ``energy=True``). ``alarm`` and ``react_at``
    per run (-1: none); ``states`` the saved states (``save_states=True``).
    """

    src: np.ndarray
    force: np.ndarray
    force_peak: np.ndarray
    body_energy: np.ndarray
    tau_ext: np.ndarray
    contact_point: np.ndarray
    tau_m: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    dq: np.ndarray
    levels: np.ndarray
    alarm: np.ndarray
    react_at: np.ndarray
    contact_start: np.ndarray
    readings: dict[str, np.ndarray]
    energy: np.ndarray | None = None
    motor_work: np.ndarray | None = None
    states: dict[str, np.ndarray] | None = None


class ImpactSimulator:
    """A batch of impacts at one commanded stiffness level against one body region.

    Parameters
    ----------
    setups : list of ImpactSetup
    level : int
        The commanded level of both joints (1..4) until a ``soften`` reaction.
    region : BodyRegion, optional
        ``None``: no body (the arm moves freely).
    plant, nominal : ArmModel, optional
        The simulated arm and the model the controller knows (defaults of ``config``).
    config, safety : mapping, optional
        The simulator's configuration and the safety study's (`safety_config`).
    friction, noise : bool
        Plant friction; sensor noise (encoder quantisation is always applied).
    surfaces : tuple of ndarray, optional
        Where the bodies are, ``p0`` (shape (2, len(setups))) and from which side the link hits
        them, ``sigma`` (shape (len(setups),)), e.g. from another level's placement; default: placed
        by a run without the body.
    """

    def __init__(self, setups: Sequence[ImpactSetup], level: int, region: BodyRegion | None = None,
                 plant: ArmModel | None = None, nominal: ArmModel | None = None,
                 config: Mapping[str, Any] | None = None, safety: Mapping[str, Any] | None = None,
                 friction: bool = True, noise: bool = True,
                 surfaces: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.setups = list(setups)
        if not self.setups:
            raise ConfigError("ImpactSimulator: expected at least one impact")
        if isinstance(level, bool) or level not in range(1, N_LEVELS + 1):
            raise ConfigError(f"ImpactSimulator level: expected 1..{N_LEVELS}, got {level!r}")
        lens = {s.n_samples for s in self.setups}
        if len(lens) != 1:
            raise DimensionError(f"ImpactSimulator: expected impacts of one length, got {sorted(lens)} samples")
        self.N = lens.pop()
        self.cfg = full_config(config)
        self.safety = safety_config(safety)
        self.level = int(level)
        self.region = region
        self.plant = true_arm(self.cfg) if plant is None else plant
        self.nominal = nominal_arm(self.cfg) if nominal is None else nominal
        self.fs = float(self.cfg["controller"]["rate"])
        rate = float(self.safety["impact"]["rate"])
        self.nsub = round(rate / self.fs)
        if self.nsub < 1 or abs(self.nsub * self.fs - rate) > 1e-9 * rate:
            raise ConfigError(f"impact.rate: expected an integer multiple of the controller rate {self.fs} Hz, "
                              f"got {rate}")
        self.h = 1.0 / rate
        self.ctrl = GainScheduledPID(self.nominal, self.cfg["controller"], self.fs)
        self.p_nom = twolink.TwoLinkParams.from_model(self.nominal)
        self.p_true = twolink.TwoLinkParams.from_model(self.plant)
        self.friction = bool(friction)
        self.noise = bool(noise)
        S = len(self.setups)
        st = lambda key: np.stack([getattr(s, key) for s in self.setups], axis=-1)  # (N + 1, 2, S)
        self.q_r, self.dq_r, self.ddq_r = st("q_r"), st("dq_r"), st("ddq_r")
        self.link = np.array([s.link for s in self.setups], dtype=np.int64)
        self.point = np.array([s.point for s in self.setups], dtype=np.float64)
        self.direction = np.array([s.direction for s in self.setups], dtype=np.float64)
        self.n_w = self.setups[0].n_warmup
        # the PID's plan at the commanded level and at level 1 (soften), per impact: (N + 1, 2, S)
        self.plans = {}
        for lv in sorted({self.level, 1}):
            levels = np.full((self.N + 1, 2), lv, dtype=np.int8)
            pl = [self.ctrl.plan(self.q_r[:, :, j], self.ddq_r[:, :, j], levels) for j in range(S)]
            self.plans[lv] = (np.stack([a for a, _ in pl], -1), np.stack([b for _, b in pl], -1))
        self.K_true = np.asarray(self.plant.stiffness_table, dtype=np.float64)
        self.K_nom = np.asarray(self.nominal.stiffness_table, dtype=np.float64)
        n = self.N - self.n_w
        self.noise_tau_J = np.zeros((self.N, 2, S))
        self.noise_tau_m = np.zeros((self.N, 2, S))
        if self.noise:
            sens = self.cfg["sensors"]
            for j, s in enumerate(self.setups):  # one stream: the joint torque's noise, then the current's
                rng = np.random.default_rng(s.noise_seed)
                self.noise_tau_J[self.n_w:, :, j] = white_noise(rng, (n, 2), sens["tau_J_noise"])
                self.noise_tau_m[self.n_w:, :, j] = white_noise(rng, (n, 2), sens["tau_m_noise"])
        rea = self.safety["reaction"]
        self.latency_n = max(1, round(float(rea["latency"]) * self.fs))
        self.reflex_n = round(float(rea["reflex_time"]) * self.fs)
        self.reflex_torque = np.asarray(rea["reflex_torque"], dtype=np.float64)
        if self.reflex_torque.shape != (2,):
            raise DimensionError(f"reaction.reflex_torque: expected 2 values, got {self.reflex_torque.shape}")
        self._packed: dict[int, dict[str, np.ndarray]] = {}  # the compiled loop's inputs per level
        self.surfaces = surfaces
        if region is not None and surfaces is None:
            self.surfaces = self.reference_surfaces()
        if self.surfaces is not None:
            p0, side = (np.asarray(a, dtype=np.float64) for a in self.surfaces)
            if p0.shape != (2, S) or side.shape != (S,) or not np.all(np.abs(side) == 1):
                raise DimensionError(f"surfaces: expected positions of shape (2, {S}) and sides +-1 of shape ({S},), "
                                     f"got {p0.shape}, {side.shape}")
            self.surfaces = (p0, side)

    # ------------------------------------------------------------ geometry
    def reference_surfaces(self) -> tuple[np.ndarray, np.ndarray]:
        """Where each impact's body stands: where the reference puts the contact point at ``k_contact``,
        hit from the side it moves to. The same place at every level (the arm's own tracking decides
        when it actually touches)."""
        k = np.array([s.k_contact for s in self.setups])
        j = np.arange(len(self.setups))
        q = self.q_r[k, :, j].T  # (2, S)
        return contact_point(q, self.link, self.point, self.p_true.a), self.direction.copy()

    # ----------------------------------------------------------- the loop
    def run(self, src: Sequence[int] | None = None, reactions: Sequence[str | Reaction] | str | None = None,
            react_at: Sequence[int] | None = None, directions: np.ndarray | None = None,
            streams: Sequence[Any] | None = None, cf_ms: float = 0.0, reset_s: float = RESET_S,
            branch: ImpactRun | None = None, save_states: bool = False, energy: bool = False,
            reference: bool = False) -> ImpactRun:
        """Integrate runs of the batch's impacts (see the module docstring).

        Parameters
        ----------
        src : sequence of int, optional
            Which impact each run replays (default: each impact once).
        reactions : reaction name(s), optional
            One per run, or one for all (default ``none``).
        react_at : sequence of int, optional
            The sample at which each run's reaction starts (-1: never); not with ``streams``.
        directions : ndarray, shape (B, 2), optional
            The reflex's direction per run (the external torque's estimate; normalised here).
        streams : sequence, optional
            One detector stream per run (``step(Sample) -> bool``), stepped on every
            recorded sample (from the end of the warm-up); its raw decision goes
            through the evaluation's causal filter and alarm (`vsadyn.metrics.AlarmFilter`).
            The detector is armed from the first sample in contact: the first alarm
            that *starts* there or later is the run's alarm (one raised before the
            contact and still held does not count, as in the evaluation), and the
            reaction starts ``latency`` later. `first_alarms` finds the same sample
            from the recording's batch decisions.
        cf_ms : float
            The continuous filter's length [ms] (0: none); with ``streams``.
        reset_s : float
            How long an alarm holds [s] (the evaluation's `vsadyn.metrics.RESET_S` by default);
            with ``streams``.
        branch : ImpactRun, optional
            An open-loop run of this batch with ``save_states``: each run starts from
            its saved state at its ``react_at`` sample (``src`` indexes that run's runs).
        save_states : bool
            Keep the state of every sample (for later branches).
        energy : bool
            Record the robot's and the body's energy and the motor's work.
        reference : bool
            Run the loop in Python, one batched NumPy step per control period (the compiled loop's
            reference in the tests); by default the compiled loop (`vsadyn.sim.compiled.impact_loop`)
            integrates every run in one call (with ``streams``, one call per recorded sample).

        Returns
        -------
        ImpactRun
        """
        S = len(self.setups)
        src = np.arange(S) if src is None else np.asarray(src, dtype=np.int64)
        B = src.size
        if src.ndim != 1 or B == 0 or np.any((src < 0) | (src >= (S if branch is None else branch.src.size))):
            raise DimensionError(f"src: expected run indices in [0, {S}), got {src}")
        if isinstance(reactions, (str, Reaction)) or reactions is None:
            reactions = [reactions or "none"] * B
        rx = [parse_reaction(r) for r in reactions]
        if len(rx) != B:
            raise DimensionError(f"reactions: expected one per run ({B}), got {len(rx)}")
        if streams is not None and (react_at is not None or branch is not None):
            raise ConfigError("run: streams decide the reaction sample; expected no react_at or branch with them")
        if streams is not None and len(streams) != B:
            raise DimensionError(f"streams: expected one per run ({B}), got {len(streams)}")
        k_r = np.full(B, -1, dtype=np.int64) if react_at is None else np.asarray(react_at, dtype=np.int64).copy()
        if k_r.shape != (B,):
            raise DimensionError(f"react_at: expected one sample per run ({B}), got shape {k_r.shape}")
        if branch is not None and (branch.states is None or np.any(k_r < 0)):
            raise ConfigError("run: a branch needs an open-loop run with save_states and a react_at >= 0 per run")
        imp = src if branch is None else branch.src[src]  # the impact of each run
        soften = np.array([r.soften for r in rx])
        mode = np.array([r.mode for r in rx])
        dirs = np.zeros((2, B))
        if np.any(mode == "reflex"):
            if directions is None:
                raise ConfigError("run: a reflex needs directions (the external torque's estimate per run)")
            d = np.asarray(directions, dtype=np.float64)
            if d.shape != (B, 2) or not np.all(np.isfinite(d)):
                raise DimensionError(f"directions: expected finite values of shape ({B}, 2), got {d.shape}")
            nrm = np.linalg.norm(d, axis=1, keepdims=True)
            dirs = np.where(nrm > 0, d / np.where(nrm > 0, nrm, 1.0), 0.0).T
        cfg, N, fs, nsub, h = self.cfg, self.N, self.fs, self.nsub, self.h
        L = self.level
        dyn = PlantDynamics(self.plant, friction=self.friction)
        ctrl = self.ctrl
        thd_L, tff_L = (a[:, :, imp] for a in self.plans[L])
        thd_1, tff_1 = (a[:, :, imp] for a in self.plans[1])
        qr, dqr, ddqr = self.q_r[:, :, imp], self.dq_r[:, :, imp], self.ddq_r[:, :, imp]
        K_L, K_1 = self.K_true[:, L - 1][:, None], self.K_true[:, 0][:, None]
        Kn_L, Kn_1 = self.K_nom[:, L - 1][:, None], self.K_nom[:, 0][:, None]
        sw = float(self.plant.switch_time)
        K_Lb = np.broadcast_to(K_L, (2, B))
        # the body
        body = self.region is not None
        if body:
            p0, side = self.surfaces[0][:, imp], self.surfaces[1][imp]
            kb, mb = self.region.stiffness, self.region.mass
            clamped = self.region.clamped
        link, a_vec, lengths = self.link[imp], self.p_true.a, self.p_true.link_lengths
        thick = float(self.safety["body"]["link_thickness"])
        zeros = np.zeros(B)
        if not reference:
            return self._run_compiled(src, imp, k_r, soften, mode, dirs, streams, cf_ms, reset_s, branch,
                                      save_states, energy)

        def contact(x: np.ndarray, b: np.ndarray) -> tuple:
            """The body's force (B,), the generalised torque on the links (2, B), the penetration and the
            contact's place on the link (B,) of a state; ``b`` is the body's offset and velocity (4, B)."""
            if not body:
                return zeros, None, zeros, zeros, None
            pen, dpen, s, J, normal = link_contact(x[0], x[2], link, side, p0 + b[0:2], b[2:4], a_vec, lengths,
                                                    thick)
            f = self.region.force(pen, dpen)
            tau_e = -f * np.einsum("xjb,xb->jb", J, normal)
            return f, tau_e, pen, s, normal

        stage_forces: list[np.ndarray] = []

        def deriv(xb: tuple[np.ndarray, np.ndarray], tau: np.ndarray, K: np.ndarray) -> tuple:
            """d/dt of the arm's state (4, 2, B) and the body's (4, B) under motor torque ``tau`` and
            stiffness ``K`` (2, B); the body's force at each evaluation goes to ``stage_forces``."""
            x, b = xb
            f, tau_e, _, _, normal = contact(x, b)
            stage_forces.append(f)
            dx = dyn.derivative(x, tau, K, zeros, zeros, zeros, tau_e=tau_e)
            if not body or clamped:
                return dx, np.zeros_like(b)
            return dx, np.concatenate([b[2:4], (f / mb) * normal])

        # the initial state, as the main simulator's: on the reference, the springs pre-deflected by gravity
        q0, dq0 = qr[0], dqr[0]
        th0 = q0 + twolink.gravity(self.p_true, q0.T).T / K_L
        x = np.stack([q0, th0, dq0, dq0])
        b = np.zeros((4, B))  # the body's offset from where it stands and its velocity
        res_q = encoder_resolution(cfg["sensors"]["link_encoder_counts"])
        res_th = encoder_resolution(cfg["sensors"]["motor_encoder_counts"])
        cutoff = float(cfg["sensors"]["velocity_cutoff"])
        qm, thm = quantise(x[0], res_q), quantise(x[1], res_th)
        est_q = VelocityEstimator(qm, fs, cutoff, v0=x[2])
        est_th = VelocityEstimator(thm, fs, cutoff, v0=x[3])
        vq, vth = est_q.v, est_th.v
        integral = np.zeros((2, B))
        k0 = 0
        if branch is not None:
            k0 = int(k_r.min())
        # outputs
        F = np.zeros((N, B)); Fpk = np.zeros((N, B)); EB = np.zeros((N, B)); SPT = np.zeros((N, B))
        TE = np.zeros((N, 2, B))
        TAU = np.zeros((N, 2, B)); Q = np.zeros((N, 2, B)); TH = np.zeros((N, 2, B)); DQ = np.zeros((N, 2, B))
        QM = np.zeros((N, 2, B)); THM = np.zeros((N, 2, B)); VQ = np.zeros((N, 2, B)); VTH = np.zeros((N, 2, B))
        QREF = np.zeros((N, 2, B)); DQREF = np.zeros((N, 2, B)); DDQREF = np.zeros((N, 2, B)); LV = np.full((N, 2, B), L, dtype=np.int8)
        E = np.zeros((N, B)) if energy else None
        W = np.zeros((N, B)) if energy else None
        saved = None
        if save_states:
            saved = {key: np.zeros((N,) + shp) for key, shp in
                     (("x", (4, 2, B)), ("b", (4, B)), ("integral", (2, B)), ("qx", (2, B)), ("qv", (2, B)),
                      ("tx", (2, B)), ("tv", (2, B)))}
        if branch is not None:  # the samples before the branch are the open loop's
            for name, arr in (("force", F), ("force_peak", Fpk), ("body_energy", EB), ("contact_point", SPT)):
                arr[:k0] = getattr(branch, name)[:k0][:, src]
            for name, arr in (("tau_m", TAU), ("q", Q), ("theta", TH), ("dq", DQ), ("tau_ext", TE)):
                arr[:k0] = getattr(branch, name)[:k0][:, :, src]
            for name, arr in (("q", QM), ("theta", THM), ("dq", VQ), ("dtheta", VTH), ("q_ref", QREF),
                              ("dq_ref", DQREF), ("ddq_ref", DDQREF)):
                arr[:k0] = branch.readings[name][:k0][:, :, src]
        alarm = np.full(B, -1, dtype=np.int64)
        armed = np.zeros(B, dtype=bool)
        # the evaluation's filter and alarm per run, stepped on every sample the detector decides
        alarm_filters = None if streams is None else [AlarmFilter(fs, cf_ms, reset_s) for _ in range(B)]
        start = np.full(B, -1, dtype=np.int64)  # first sample in contact
        if branch is not None:
            start[:] = branch.contact_start[src]
            armed[:] = start >= 0
        # the reaction's state per run
        hold_q = np.zeros((2, B)); hold_th = np.zeros((2, B)); held = np.zeros(B, dtype=bool)
        work = np.zeros(B)
        is_track, is_stop = mode == "track", mode == "stop"
        is_reflex, is_zero = mode == "reflex", mode == "zero_g"
        t_rec = (np.arange(N) - self.n_w) / fs
        for k in range(k0, N):
            if k > k0 or (branch is None and k > 0):
                qm, thm = quantise(x[0], res_q), quantise(x[1], res_th)
                vq, vth = est_q.step(qm), est_th.step(thm)
            if branch is not None:
                wait = k <= k_r  # not branched yet: the open loop's state at k (the branch starts at k_r)
                if np.any(wait):
                    st, w_src = branch.states, src[wait]
                    x[:, :, wait] = st["x"][k][:, :, w_src]
                    b[:, wait] = st["b"][k][:, w_src]
                    integral[:, wait] = st["integral"][k][:, w_src]
                    est_q.x[:, wait], est_q.v[:, wait] = st["qx"][k][:, w_src], st["qv"][k][:, w_src]
                    est_th.x[:, wait], est_th.v[:, wait] = st["tx"][k][:, w_src], st["tv"][k][:, w_src]
                qm, thm, vq, vth = est_q.x.copy(), est_th.x.copy(), est_q.v.copy(), est_th.v.copy()
            if saved is not None:
                saved["x"][k] = x; saved["b"][k] = b; saved["integral"][k] = integral
                saved["qx"][k] = est_q.x; saved["qv"][k] = est_q.v
                saved["tx"][k] = est_th.x; saved["tv"][k] = est_th.v
            f_k, te_k, _, s_k, _ = contact(x, b)
            F[k] = f_k
            if te_k is not None:
                TE[k] = te_k
                SPT[k] = np.where(f_k > 0, s_k, 0.0)
            start[(f_k > 0) & (start < 0)] = k
            armed |= start >= 0
            # the reaction's switches at this sample
            act = (k_r >= 0) & (k >= k_r)
            soft = act & soften
            lvl = np.where(soft, 1, L)
            g = ctrl.gains_at(np.broadcast_to(lvl - 1, (2, B)))  # (2, B, 4)
            # holds start now (stop) or when the reflex ends
            start_hold = act & ((is_stop & (k == k_r)) | (is_reflex & (k == k_r + self.reflex_n)))
            if np.any(start_hold):
                hold_q[:, start_hold] = qm[:, start_hold]
                hold_th[:, start_hold] = thm[:, start_hold]
                held |= start_hold
            # the PID of the current level: its plan, or the level-1 plan once softened
            thd = np.where(soft, thd_1[k], thd_L[k])
            tff = np.where(soft, tff_1[k], tff_L[k])
            track = ~act | is_track
            q_ref = qr[k].copy()
            dq_ref = np.where(track, dqr[k], 0.0)
            ddq_ref = np.where(track, ddqr[k], 0.0)
            # the PID on the tracking runs' integrals (a reacting run's integral stays where it was)
            tau, integral = pid_torque(g, thd, tff, q_ref, dqr[k], qm, vq, thm, vth, integral, ctrl.dt,
                                       ctrl.integral_limit, ctrl.tau_max, advance=track)
            if not np.all(track):  # the reactions' commands replace the PID's where a run reacts
                g_q = twolink.gravity(self.p_nom, qm.T).T
                hold = act & held
                if np.any(hold):
                    g_h = twolink.gravity(self.p_nom, hold_q.T).T
                    tau = np.where(hold, stop_torque(g, g_h, hold_th, vq, thm, vth), tau)
                    q_ref = np.where(hold, hold_q, q_ref)
                reflexing = act & is_reflex & ~held
                if np.any(reflexing):
                    push = self.reflex_torque[:, None] * dirs
                    tau = np.where(reflexing, retract_torque(g, g_q, push, vq, vth), tau)
                    q_ref = np.where(reflexing, qm, q_ref)
                zero_g = act & is_zero
                if np.any(zero_g):
                    tau = np.where(zero_g, zero_g_torque(g, g_q, vq, vth), tau)
                    q_ref = np.where(zero_g, qm, q_ref)
                tau = saturate(tau, ctrl.tau_max)
            Q[k] = x[0]; TH[k] = x[1]; DQ[k] = x[2]; TAU[k] = tau
            QM[k] = qm; THM[k] = thm; VQ[k] = vq; VTH[k] = vth
            QREF[k] = q_ref; DQREF[k] = dq_ref; DDQREF[k] = ddq_ref
            LV[k] = lvl[None, :]
            # the detectors in the loop: the sample as the recording will hold it
            if streams is not None and k >= self.n_w:
                Kn = np.where(soft, Kn_1, Kn_L)
                tJ = reported_joint_torque(thm, qm, Kn) + self.noise_tau_J[k][:, imp]
                tM = tau + self.noise_tau_m[k][:, imp]
                for j in range(B):
                    smp = Sample(t=float(t_rec[k]), q=qm[:, j].copy(), dq=vq[:, j].copy(), theta=thm[:, j].copy(),
                                 dtheta=vth[:, j].copy(), tau_J=tJ[:, j].copy(), tau_m=tM[:, j].copy(),
                                 q_ref=q_ref[:, j].copy(), dq_ref=dq_ref[:, j].copy(),
                                 ddq_ref=ddq_ref[:, j].copy(), stiffness_level=LV[k][:, j].copy())
                    starts = alarm_filters[j].step(bool(streams[j].step(smp)))  # stepped armed or not
                    if starts and armed[j] and alarm[j] < 0:
                        alarm[j] = k
                        k_r[j] = k + self.latency_n

            def stiffness(frac: float, k: int = k, soft: np.ndarray = soft) -> np.ndarray:
                """The springs' stiffness a fraction ``frac`` of this period on: the level's, blending to
                level 1 over the switch time after a soften."""
                if not np.any(soft):
                    return K_Lb
                ts = (k - k_r + frac) / fs
                blend = smoothstep(ts / sw) if sw > 0 else np.ones(B)
                return np.where(soft, K_L + (K_1 - K_L) * blend, K_L)

            th_start = x[1].copy()
            peak = f_k.copy()
            for i in range(nsub):  # the motor torque held, the stiffness at the step's start, middle and end
                stage_forces.clear()
                x, b = rk4_step(deriv, (x, b), h, ((tau, stiffness(i / nsub)), (tau, stiffness((i + 0.5) / nsub)),
                                                   (tau, stiffness((i + 1.0) / nsub))))
                peak = np.maximum.reduce([peak, *stage_forces])
            f_end, _, pen, _, _ = contact(x, b)
            Fpk[k] = np.maximum(peak, f_end)
            if body:
                EB[k] = 0.5 * kb * np.maximum(pen, 0.0) ** 2 + (0.0 if clamped else 0.5 * mb * np.sum(b[2:4] ** 2, axis=0))
            if energy:
                work = work + np.sum(tau * (x[1] - th_start), axis=0)
                W[k] = work
                E[k] = dyn.energy(x, stiffness(1.0)) + EB[k]
        readings = {"q": QM, "theta": THM, "dq": VQ, "dtheta": VTH, "q_ref": QREF, "dq_ref": DQREF, "ddq_ref": DDQREF}
        return ImpactRun(src=imp if branch is None else src, force=F, force_peak=Fpk, body_energy=EB,
                         tau_ext=TE, contact_point=SPT, tau_m=TAU,
                         q=Q, theta=TH, dq=DQ, levels=LV, alarm=alarm, react_at=k_r, contact_start=start,
                         readings=readings, energy=E, motor_work=W, states=saved)

    def _run_compiled(self, src: np.ndarray, imp: np.ndarray, k_r: np.ndarray, soften: np.ndarray,
                      mode: np.ndarray, dirs: np.ndarray, streams: Sequence[Any] | None, cf_ms: float,
                      reset_s: float, branch: ImpactRun | None, save_states: bool, energy: bool) -> ImpactRun:
        """`run` on the compiled loop (`vsadyn.sim.compiled.impact_loop`), its arguments checked by `run`."""
        N, fs, L, B = self.N, self.fs, self.level, src.size
        cfg = self.cfg
        dyn = PlantDynamics(self.plant, friction=self.friction)
        ctrl = self.ctrl
        body = self.region is not None
        alarm_filters = None if streams is None else [AlarmFilter(fs, cf_ms, reset_s) for _ in range(B)]
        packed = self._packed_inputs(L)
        # the plant's rows of the compiled right-hand side: one plant for every run, no unmodelled effect
        lc = np.ascontiguousarray(dyn._link_rows(1)[0])
        pp = np.ascontiguousarray(plant_constants(dyn, 1)[0])
        fe = np.ascontiguousarray(effect_constants(None, 1)[0])
        umot = np.concatenate([dyn.fc[1, :, 0], dyn.fv[1, :, 0], dyn.fs[1, :, 0]])
        flags = rhs_flags(dyn, band=False, cable=False, external=body)
        gnom = np.stack([self.p_nom.u1, self.p_nom.h[1], self.p_nom.g0]).astype(np.float64)
        res_q = encoder_resolution(cfg["sensors"]["link_encoder_counts"])
        res_th = encoder_resolution(cfg["sensors"]["motor_encoder_counts"])
        alpha_v = velocity_alpha(float(cfg["sensors"]["velocity_cutoff"]), fs)
        cpar = np.zeros(compiled.N_CPAR)
        cpar[[compiled._C_DT, compiled._C_ILIM, compiled._C_FS, compiled._C_ALPHA, compiled._C_RESQ,
              compiled._C_RESTH, compiled._C_H, compiled._C_SW]] = (
            ctrl.dt, ctrl.integral_limit, fs, alpha_v, res_q, res_th, self.h, float(self.plant.switch_time))
        K_L = np.ascontiguousarray(self.K_true[:, L - 1])
        K_1 = np.ascontiguousarray(self.K_true[:, 0])
        modes = np.array([MODES.index(m) for m in mode], dtype=np.int64)
        push = np.ascontiguousarray(self.reflex_torque[:, None] * dirs)
        bpar = np.ones(compiled.N_BPAR)
        p0, side = np.zeros((2, B)), np.ones(B)
        if body:
            bpar[[compiled._B_K, compiled._B_M, compiled._B_ALPHA, compiled._B_THICK, compiled._B_L0,
                  compiled._B_L1, compiled._B_A0, compiled._B_A1]] = (
                self.region.stiffness, self.region.mass, self.region.alpha,
                float(self.safety["body"]["link_thickness"]), *self.p_true.link_lengths, *self.p_true.a)
            p0 = np.ascontiguousarray(self.surfaces[0][:, imp])
            side = np.ascontiguousarray(self.surfaces[1][imp], dtype=np.float64)
        on2 = (self.link[imp] == 1).astype(np.float64)
        # outputs, and the state the loop reads and writes back
        o1 = np.zeros((compiled.N_O1, N, B))  # (zero where nothing is written: no body, no contact point)
        o2 = np.zeros((compiled.N_O2, N, 2, B))
        lv = np.empty((N, 2, B), dtype=np.int8)
        xe = np.zeros((N if energy else 1, 8, B))
        ke = np.zeros((N if energy else 1, 2, B))
        sv_x = np.zeros((N if save_states else 1, 8, B))
        sv_b = np.zeros((N if save_states else 1, 4, B))
        sv_2 = np.zeros((N if save_states else 1, 5, 2, B))
        st_h = np.zeros((2, 2, B))
        held = np.zeros(B, dtype=bool)
        if branch is None:  # the initial state, as the main simulator's: on the reference, springs pre-deflected
            q0, dq0 = self.q_r[0][:, imp], self.dq_r[0][:, imp]
            th0 = q0 + twolink.gravity(self.p_true, q0.T).T / K_L[:, None]
            st_x = np.ascontiguousarray(np.stack([q0, th0, dq0, dq0]).reshape(8, B))
            st_b = np.zeros((4, B))
            st_i = np.zeros((2, B))
            st_e = np.ascontiguousarray(np.stack([quantise(q0, res_q), dq0, quantise(th0, res_th), dq0]))
            start = np.full(B, -1, dtype=np.int64)
            k_from = np.zeros(B, dtype=np.int64)
        else:  # each run from the open loop's state at its reaction sample, the open loop's samples before it
            st = branch.states
            at = lambda a, axes: np.ascontiguousarray(np.moveaxis(a[k_r, ..., src], 0, -1)).reshape(axes)
            st_x = at(st["x"], (8, B))
            st_b = at(st["b"], (4, B))
            st_i = at(st["integral"], (2, B))
            st_e = np.ascontiguousarray(np.stack([at(st[key], (2, B)) for key in ("qx", "qv", "tx", "tv")]))
            start = branch.contact_start[src].astype(np.int64)
            k_from = k_r.copy()
            # the open loop's samples before each run's reaction sample
            before = lambda a, out: compiled.take_before(np.ascontiguousarray(a).reshape(N, -1, a.shape[-1]), src,
                                                         k_r, out.reshape(N, -1, B))
            for i, name in enumerate(("force", "force_peak", "body_energy", "contact_point")):
                before(getattr(branch, name), o1[i])
            for i, arr in enumerate((branch.tau_ext, branch.tau_m, branch.q, branch.theta, branch.dq,
                                     *(branch.readings[key] for key in _READINGS))):
                before(arr, o2[i])
            before(branch.levels, lv)
            if save_states:
                before(st["x"], sv_x)
                before(st["b"], sv_b)
                for i, key in enumerate(("integral", "qx", "qv", "tx", "tv")):
                    sv_2[:, i] = st[key][..., src]

        def loop(k_to: int, fresh: np.ndarray) -> None:
            compiled.impact_loop(k_from, k_to, fresh, imp, packed["ref"], packed["plans"], ctrl.gains, L, self.nsub,
                                 cpar, ctrl.tau_max, lc, pp, fe, umot, flags, gnom, K_L, K_1, soften, modes, k_r,
                                 self.reflex_n, push, body, self.region is not None and self.region.clamped, bpar,
                                 p0, side, on2, st_x, st_b, st_i, st_e, st_h, held, start, o1, o2, lv, bool(energy),
                                 xe, ke, bool(save_states), sv_x, sv_b, sv_2)

        alarm = np.full(B, -1, dtype=np.int64)
        if streams is None:
            loop(N, np.ones(B, dtype=bool))
        else:  # the detectors between the samples: the loop to the end of the warm-up, then one sample a call
            loop(self.n_w, np.ones(B, dtype=bool))
            t_rec = (np.arange(N) - self.n_w) / fs
            Kn_L, Kn_1 = self.K_nom[:, L - 1][:, None], self.K_nom[:, 0][:, None]
            tr = {key: o2[compiled.O2_QM + i] for i, key in enumerate(_READINGS)}
            for k in range(self.n_w, N):
                k_from[:] = k
                loop(k + 1, np.full(B, k == 0))
                soft = (k_r >= 0) & (k >= k_r) & soften
                qm, thm = tr["q"][k], tr["theta"][k]
                tJ = reported_joint_torque(thm, qm, np.where(soft, Kn_1, Kn_L)) + self.noise_tau_J[k][:, imp]
                tM = o2[compiled.O2_TAU, k] + self.noise_tau_m[k][:, imp]
                for j in range(B):
                    smp = Sample(t=float(t_rec[k]), q=qm[:, j].copy(), dq=tr["dq"][k][:, j].copy(),
                                 theta=thm[:, j].copy(), dtheta=tr["dtheta"][k][:, j].copy(),
                                 tau_J=tJ[:, j].copy(), tau_m=tM[:, j].copy(), q_ref=tr["q_ref"][k][:, j].copy(),
                                 dq_ref=tr["dq_ref"][k][:, j].copy(), ddq_ref=tr["ddq_ref"][k][:, j].copy(),
                                 stiffness_level=lv[k][:, j].copy())
                    starts = alarm_filters[j].step(bool(streams[j].step(smp)))  # stepped armed or not
                    if starts and start[j] >= 0 and alarm[j] < 0:
                        alarm[j] = k
                        k_r[j] = k + self.latency_n
        E = W = None
        if energy:  # the robot's and the body's energy at each period's end, the motor's work up to it
            x_end = xe.reshape(N, 4, 2, B)
            W = np.cumsum(np.sum(o2[compiled.O2_TAU] * (x_end[:, 1] - o2[compiled.O2_THETA]), axis=1), axis=0)
            flat = lambda a: np.moveaxis(a, 0, -2).reshape(a.shape[1:-1] + (N * B,))
            E = dyn.energy(flat(x_end), flat(ke)).reshape(N, B) + o1[compiled.O1_BODY_ENERGY]
        saved = None
        if save_states:
            saved = {"x": sv_x.reshape(N, 4, 2, B), "b": sv_b}
            saved.update({key: sv_2[:, i] for i, key in enumerate(("integral", "qx", "qv", "tx", "tv"))})
        readings = {key: o2[compiled.O2_QM + i] for i, key in enumerate(_READINGS)}
        return ImpactRun(src=imp if branch is None else src, force=o1[compiled.O1_FORCE],
                         force_peak=o1[compiled.O1_PEAK], body_energy=o1[compiled.O1_BODY_ENERGY],
                         tau_ext=o2[compiled.O2_TAU_EXT], contact_point=o1[compiled.O1_POINT],
                         tau_m=o2[compiled.O2_TAU], q=o2[compiled.O2_Q], theta=o2[compiled.O2_THETA],
                         dq=o2[compiled.O2_DQ], levels=lv, alarm=alarm, react_at=k_r, contact_start=start,
                         readings=readings, energy=E, motor_work=W, states=saved)

    def _packed_inputs(self, level: int) -> dict[str, np.ndarray]:
        """The reference (3, N + 1, 2, S) and the PID's plans at ``level`` and at level 1 (4, N + 1, 2, S) as the
        compiled loop reads them (built once per level)."""
        cache = self._packed
        if level not in cache:
            cache[level] = {"ref": np.ascontiguousarray(np.stack([self.q_r, self.dq_r, self.ddq_r])),
                            "plans": np.ascontiguousarray(np.stack([*self.plans[level], *self.plans[1]]))}
        return cache[level]

    # -------------------------------------------------------------- alarms
    def first_alarms(self, run: ImpactRun, decisions: Sequence[np.ndarray], cf_ms: float = 0.0,
                     reset_s: float = RESET_S) -> tuple[np.ndarray, np.ndarray]:
        """Each run's alarm from its recording's raw decisions, the sample an in-loop run with ``streams`` finds.

        The alarms are the evaluation's (`vsadyn.metrics.alarm_starts` after the causal
        `vsadyn.metrics.filtered_runs`, what `vsadyn.metrics.AlarmFilter` streams); a run's
        alarm is the first that starts at or after its contact start (``run.contact_start``),
        none for a run that never touches.

        Parameters
        ----------
        run : ImpactRun
            The runs the recordings come from (`recordings`), e.g. the open loop.
        decisions : sequence of ndarray of bool, each shape (N - n_warmup,)
            One raw decision per run of ``run`` and per sample of its recording
            (e.g. a detector's ``predict`` on it).
        cf_ms : float
            The continuous filter's length [ms] (0: none).
        reset_s : float
            How long an alarm holds [s].

        Returns
        -------
        alarm : ndarray of int64, shape (B,)
            The alarm's sample in the run (warm-up included; -1: none).
        before : ndarray of bool, shape (B,)
            Whether an alarm started before the contact (every alarm of a run that never touches).
        """
        B = run.src.size
        if len(decisions) != B:
            raise DimensionError(f"decisions: expected one per run ({B}), got {len(decisions)}")
        n = max(1, cf_samples(cf_ms, self.fs))
        reset = reset_samples(reset_s, self.fs)
        n_rec = self.N - self.n_w
        alarm = np.full(B, -1, dtype=np.int64)
        before = np.zeros(B, dtype=bool)
        for j, dec in enumerate(decisions):
            if np.shape(dec) != (n_rec,):
                raise DimensionError(f"decisions[{j}]: expected shape ({n_rec},) (one per recorded sample), "
                                     f"got {np.shape(dec)}")
            starts = alarm_starts(*filtered_runs(*runs_from_decision(dec), n, "causal"), reset) + self.n_w
            c = int(run.contact_start[j])
            after = starts[starts >= c] if c >= 0 else starts[:0]
            alarm[j] = after[0] if after.size else -1
            before[j] = bool(np.any(starts < c)) if c >= 0 else bool(starts.size)
        return alarm, before

    # ---------------------------------------------------------- recordings
    def recordings(self, run: ImpactRun, meta: Mapping[str, Any] | None = None) -> list[Recording]:
        """The robot's recordings of the runs of ``run`` (warm-up dropped), as a detector sees them.

        ``label`` is 1 while the body's force exceeds the simulator's
        ``collision.switch_threshold``; ``tau_ext`` is the body's true generalised torque.
        """
        out = []
        a = self.n_w
        thr = float(self.cfg["collision"]["switch_threshold"])
        for j in range(run.src.size):
            i = int(run.src[j])
            s = self.setups[i]
            lv = run.levels[a:, :, j].copy()
            Kn = self.K_nom[np.arange(2)[None, :], lv.astype(np.int64) - 1]
            qm, thm = run.readings["q"][a:, :, j], run.readings["theta"][a:, :, j]
            tau_J = reported_joint_torque(thm, qm, Kn) + self.noise_tau_J[a:, :, i]
            tau_m = run.tau_m[a:, :, j] + self.noise_tau_m[a:, :, i]
            force = run.force[a:, j]
            link = np.where(force > 0, s.link, -1).astype(np.int8)
            tau_ext = run.tau_ext[a:, :, j].copy()
            m = {"name": f"impact-{s.seed}-{s.index}-level{self.level}", "seed": s.seed, "impact": s.describe(),
                 "level": self.level, "version": __version__,
                 "region": None if self.region is None else self.region.key,
                 "assumptions": "simulated DVSA arm hitting a body region (ISO/TS 15066 Annex A values)"}
            m.update(meta or {})
            n = qm.shape[0]
            out.append(Recording(
                t=np.arange(n) / self.fs, q=qm.copy(), dq=run.readings["dq"][a:, :, j].copy(), theta=thm.copy(),
                dtheta=run.readings["dtheta"][a:, :, j].copy(), tau_J=tau_J, tau_m=tau_m,
                q_ref=run.readings["q_ref"][a:, :, j].copy(), dq_ref=run.readings["dq_ref"][a:, :, j].copy(),
                ddq_ref=run.readings["ddq_ref"][a:, :, j].copy(), stiffness_level=lv,
                label=switch_label(force, thr), contact_link=link, contact_force=force.copy(),
                contact_point=run.contact_point[a:, j].copy(), tau_ext=tau_ext,
                q_true=run.q[a:, :, j].copy(), dq_true=run.dq[a:, :, j].copy(), meta=m, fs=self.fs))
        return out
