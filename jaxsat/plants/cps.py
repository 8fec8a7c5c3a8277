"""CPS plant: an emulation of the LINCS quadrotor-in-the-loop lab (SPEC section 3, "LINCS CPS").

Each plant step (one control period dt of the inner "space" plant):

1. the inner plant advances the simulated deputies under the commanded thrust (s0 -> s1);
2. the space trajectory between s0 and s1 (cubic Hermite in position/velocity) is scaled into
   the lab and, at the lab rate (``lab_rate`` Hz, a ``jax.lax.scan`` of dt * lab_rate
   substeps), each emulated quadrotor tracks it: motion capture (noise, latency) -> velocity
   estimate -> PD + feed-forward -> lab safety filter -> tilt/vertical limits -> thrust lag,
   drag and Ornstein-Uhlenbeck gusts (exact ZOH per substep);
3. the measured lab state (latest capture, velocity differenced over ``feedback_vel_window``)
   is scaled back to the space frame. Coupling ``"state_feedback"`` (LINCS): it replaces the
   simulated state of every emulated deputy (``inner.with_true_state``), so lab errors enter
   the space dynamics amplified by 1/scale. Coupling ``"observation"``: the inner plant is
   untouched and the measured state only forms the observation.

``emulated`` marks which deputies fly in the lab (mixed setups); the others are simulated only
and are bitwise those of the inner plant. The inner plant is a constructor field (a plant never
imports another plant) and is used only through the Plant interface.

Certified envelope (state feedback): per lab substep of h s, in the lab frame scaled by
1/scale. The quadrotor's exact ZOH model has a(t) = u + (a_0 - u) exp(-t/lag), between a_0 and
the held command u, so |v'| <= F + drag V with F = max(|a_0|, |u|) + |gust|, V = |v_0| + F h,
and |v''| <= |u - a_0|/lag + drag |v'|; simulated deputies (and ideal tracking) follow the
cubic Hermite reference, whose acceleration is linear in time (its ends bound it) and whose
jerk is constant. The fed-back state's jump at the tick end is a sample: the path is not
continuous there (docs/sim_plant.md, "Certified limits between samples").
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxsat.dynamics.lab_safety import SafetyParams, lab_safety_filter
from jaxsat.dynamics.quadrotor import (
    GustParams,
    LabFrame,
    MocapParams,
    QuadParams,
    clip_acceleration,
    hermite_reference,
    lab_to_space,
    mocap_estimate,
    mocap_push,
    ou_step,
    quad_discretize,
    quad_step,
    space_to_lab,
    tracking_command,
)
from jaxsat.params import config
from jaxsat.plants.base import (
    Envelope,
    Plant,
    WrappedPlant,
    certify,
    envelope_merge,
    envelope_of,
    interval_bounds,
)
from jaxsat.validation import check_range

__all__ = ["CPSPlant", "CPSState", "COUPLINGS"]

COUPLINGS = ("state_feedback", "observation")
VELOCITY_SOURCES = ("difference", "ideal")


@struct.dataclass
class CPSState:
    """Inner plant state plus the lab: quad states, gusts, capture buffer, last measurement."""

    inner: Any  # the inner (space) plant's state
    quad: jax.Array  # (A, 3 lab axes, 3 [p, v, a]) true quadrotor state, m, m/s, m/s^2
    gust: jax.Array  # (A, 3) OU gust acceleration, m/s^2
    buf: jax.Array  # (A, Lc, 6) newest captures (noisy position, true velocity), newest first
    hist: jax.Array  # (A, Lf, 6) the same stream, long enough for the fed-back velocity
    meas: jax.Array  # (A, 6) last measured state scaled to the Hill frame, m, m/s
    filter_frac: jax.Array  # (A,) fraction of the last step's substeps the lab filter acted
    env: Envelope  # extremes over the last step's lab substeps (true quads, space frame)


@config(static=("emulated", "coupling", "lab_rate", "frame", "velocity_source", "ideal_tracking"))
class CPSPlant(WrappedPlant):
    """Emulated hardware in the loop around an inner space plant (see the module docstring).

    Data: the inner plant's data, the quadrotor gains and limits, the gusts, the capture noise
    and the lab safety filter's numbers; static: the modes, the lab rate, the lab frame and
    everything that sets a loop or buffer length (see the parameter classes).
    """

    inner: Plant
    emulated: tuple[bool, ...] | None = None  # per deputy; None: all emulated
    coupling: str = "state_feedback"
    lab_rate: float = 100.0  # Hz, lab physics, controller and motion-capture rate
    frame: LabFrame = LabFrame()
    quad: QuadParams = QuadParams()
    gust: GustParams = GustParams()
    mocap: MocapParams = MocapParams()
    safety: SafetyParams = SafetyParams()
    velocity_source: str = "difference"  # "ideal": the capture reports the true velocity
    ideal_tracking: bool = False  # quadrotor follows the reference exactly (limit case)

    def __post_init__(self):
        o = "CPSPlant"
        if not isinstance(self.inner, Plant):
            raise ValueError(f"{o}.inner must be a jaxsat Plant, got {type(self.inner).__name__}")
        if self.coupling not in COUPLINGS:
            raise ValueError(f"{o}.coupling must be one of {COUPLINGS}, got {self.coupling!r}")
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ValueError(
                f"{o}.velocity_source must be one of {VELOCITY_SOURCES}, "
                f"got {self.velocity_source!r}"
            )
        if self.emulated is not None:
            if not (
                isinstance(self.emulated, tuple)
                and len(self.emulated) > 0
                and all(isinstance(e, (bool, np.bool_)) for e in self.emulated)
            ):
                raise ValueError(
                    f"{o}.emulated must be None or a non-empty tuple of bools (one per "
                    f"deputy), got {self.emulated!r}"
                )
        check_range(o, "lab_rate", self.lab_rate, 1.0, 10000.0)
        s = self.lab_rate * self.dt
        if abs(s - round(s)) > 1e-9 * max(1.0, s) or round(s) < 1:
            raise ValueError(
                f"{o}.lab_rate * inner.dt must be a whole number >= 1 of lab substeps, got "
                f"{self.lab_rate} Hz * {self.dt} s = {s}"
            )
        for name in ("ctrl_vel_window", "feedback_vel_window"):
            val = getattr(self.mocap, name)
            if round(val * self.lab_rate) < 1:
                raise ValueError(
                    f"{o}.mocap.{name} must be >= one lab sample (1/{self.lab_rate} s), got {val}"
                )

    # lab timing ----------------------------------------------------------------------------
    @property
    def substeps(self) -> int:
        """Lab substeps per plant step."""
        return int(round(self.lab_rate * self.dt))

    @property
    def h(self) -> float:
        """Lab sample period, s."""
        return self.dt / self.substeps

    @property
    def delay(self) -> int:
        """Capture latency in lab samples."""
        return int(round(self.mocap.latency * self.lab_rate))

    @property
    def ctrl_window(self) -> int:
        return max(1, int(round(self.mocap.ctrl_vel_window * self.lab_rate)))

    @property
    def feedback_window(self) -> int:
        return max(1, int(round(self.mocap.feedback_vel_window * self.lab_rate)))

    @property
    def buffer_len(self) -> int:
        """Captures kept for the lab controller (updated every lab sample)."""
        return self.delay + self.ctrl_window + 1

    @property
    def history_len(self) -> int:
        """Captures kept for the fed-back state (updated once per plant step)."""
        return self.delay + self.feedback_window + 1

    # helpers -------------------------------------------------------------------------------
    def _mask(self, A: int) -> jax.Array:
        if self.emulated is None:
            return jnp.ones((A,), bool)
        if len(self.emulated) != A:
            raise ValueError(
                f"CPSPlant.emulated has {len(self.emulated)} entries but the state has {A} deputies"
            )
        return jnp.asarray(self.emulated, bool)

    def _to_lab(self, rel):
        fr = self.frame
        return space_to_lab(rel, fr.matrix, np.asarray(fr.origin, float), fr.scale)

    def _to_space(self, lab):
        fr = self.frame
        return lab_to_space(lab, fr.matrix, np.asarray(fr.origin, float), fr.scale)

    def _measure(self, buf, window, h):
        """Measured lab state (A, 6) from a capture history, newest first, samples h s apart."""
        p, v = mocap_estimate(buf, self.delay, window, h)
        if self.velocity_source == "ideal":
            v = buf[:, self.delay, 3:]
        return jnp.concatenate([p, v], axis=-1)

    # Plant interface -----------------------------------------------------------------------
    def init(self, rel0, key):
        """CPS state from Hill relative states rel0 (A, 6); the lab starts on the reference."""
        if key is None:
            raise ValueError("CPSPlant.init needs a PRNG key (gusts and capture noise)")
        k_inner, k_gust, k_cap = jax.random.split(key, 3)
        inner = self.inner.init(rel0, k_inner)
        s0 = self.inner.true_state(inner)
        dtype = s0.dtype
        A = s0.shape[0]
        self._mask(A)
        lab = self._to_lab(s0)
        quad = jnp.stack([lab[:, :3], lab[:, 3:], jnp.zeros_like(lab[:, :3])], axis=-1)
        gust = jnp.asarray(self.gust.sigma, dtype) * jax.random.normal(k_gust, (A, 3), dtype)
        # constant-velocity history, newest first, so the first estimates are consistent
        L = max(self.buffer_len, self.history_len)
        ages = jnp.arange(L, dtype=dtype) * self.h
        pos = lab[:, None, :3] - ages[None, :, None] * lab[:, None, 3:]
        pos = pos + self.mocap.noise_std * jax.random.normal(k_cap, pos.shape, dtype)
        vel = jnp.broadcast_to(lab[:, None, 3:], pos.shape)
        hist = jnp.concatenate([pos, vel], axis=-1)
        meas = self._to_space(self._measure(hist, self.feedback_window, self.h))
        return CPSState(
            inner=inner,
            quad=quad,
            gust=gust,
            buf=hist[:, : self.buffer_len],
            hist=hist[:, : self.history_len],
            meas=meas,
            filter_frac=jnp.zeros((A,), dtype),
            env=envelope_of(s0),
        )

    def step(self, state: CPSState, thrust, key):
        """One control period: inner step, lab tracking at the lab rate, coupling."""
        return self._advance(state, thrust, key, trace=False)[0]

    def step_trace(self, state: CPSState, thrust, key):
        """step, plus the true lab states at every lab substep -> (state, (S, A, 6))."""
        return self._advance(state, thrust, key, trace=True)

    def _advance(self, state: CPSState, thrust, key, trace: bool):
        if key is None:
            raise ValueError("CPSPlant.step needs a PRNG key (gusts and capture noise)")
        k_inner, k_lab = jax.random.split(key)
        s0 = self.inner.true_state(state.inner)
        inner1 = self.inner.step(state.inner, thrust, k_inner)
        s1 = self.inner.true_state(inner1)
        dtype = s1.dtype
        A = s1.shape[0]
        mask = self._mask(A)
        L0, L1 = self._to_lab(s0), self._to_lab(s1)
        P0, V0, P1, V1 = L0[:, :3], L0[:, 3:], L1[:, :3], L1[:, 3:]
        # the step's actual duration (an inner plant with timing jitter varies it)
        T = self.inner.elapsed(inner1) - self.inner.elapsed(state.inner)
        S = self.substeps
        h = T / S
        qp, sp, fr = self.quad, self.safety, self.frame
        Ad, Bd = quad_discretize(qp.thrust_lag, qp.drag, h, 2.0 * self.h, dtype)
        kp, kd = qp.kp, qp.kd
        lo, hi = fr.lo, fr.hi
        sigma = self.gust.sigma

        def body(carry, inp):
            x, w, buf, nint, env = carry
            pr0, vr0, ar0, pr1, vr1, ar1, xi_g, xi_m = inp
            a_ff = (vr1 - vr0) / h
            if self.ideal_tracking:
                x_new = jnp.stack([pr1, vr1, a_ff], axis=-1)
                inter = jnp.zeros((A,), bool)
            else:
                meas = self._measure(buf, self.ctrl_window, h)
                p_m, v_m = meas[:, :3], meas[:, 3:]
                ff = a_ff if qp.feedforward else jnp.zeros_like(a_ff)
                u = tracking_command(pr0, vr0, ff, p_m, v_m, kp=kp, kd=kd)
                if sp.enabled:
                    u, inter = lab_safety_filter(p_m, v_m, u, mask, lo=lo, hi=hi, sp=sp)
                else:
                    inter = jnp.zeros((A,), bool)
                u = clip_acceleration(u, qp.accel_h_max, qp.accel_z_max)
                x_new = quad_step(x, u, w, Ad, Bd)
            w_new = ou_step(w, sigma, self.gust.tau, h, xi_g)
            sample = jnp.concatenate(
                [x_new[..., 0] + self.mocap.noise_std * xi_m, x_new[..., 1]], -1
            )
            buf = mocap_push(buf, sample)
            lab_true = jnp.concatenate([x_new[..., 0], x_new[..., 1]], axis=-1)
            lab = lab_true if trace else None
            # the true state in the space frame: the quadrotor (emulated) or the reference
            now = jnp.where(mask[:, None], lab_true, jnp.concatenate([pr1, vr1], axis=-1))
            env = envelope_merge(env, envelope_of(self._to_space(now)))
            if self.ideal_tracking:
                u = jnp.zeros_like(pr0)
            ref = (pr0, vr0, ar0, pr1, vr1, ar1, jr)
            env = certify(env, self._lab_interval(x, x_new, u, w, ref, h, mask))
            return (x_new, w_new, buf, nint + inter.astype(dtype), env), (sample, lab)

        xi = jax.random.normal(k_lab, (2, S, A, 3), dtype)  # gust and capture noise
        # the reference at every lab sample, vectorized outside the loop: (S + 1, A, 3)
        taus = (jnp.arange(S + 1, dtype=dtype) * h)[:, None, None]
        pr, vr = hermite_reference(P0, V0, P1, V1, T, taus)
        # the reference's acceleration 2 c2 + 6 c3 tau and constant jerk 6 c3
        c2 = (3.0 * (P1 - P0) - (2.0 * V0 + V1) * T) / T**2
        c3 = (2.0 * (P0 - P1) + (V0 + V1) * T) / T**3
        ar = 2.0 * c2 + 6.0 * c3 * taus
        jr = 6.0 * c3
        env0 = envelope_of(self.true_state(state))
        carry0 = (state.quad, state.gust, state.buf, jnp.zeros((A,), dtype), env0)
        (quad, gust, buf, nint, env), (samples, lab_traj) = jax.lax.scan(
            body, carry0, (pr[:-1], vr[:-1], ar[:-1], pr[1:], vr[1:], ar[1:], xi[0], xi[1])
        )
        # the step's captures (S, A, 6), oldest first, prepended newest-first to the history
        stream = jnp.concatenate([jnp.swapaxes(samples[::-1], 0, 1), state.hist], axis=1)
        hist = stream[:, : self.history_len]
        meas = self._to_space(self._measure(hist, self.feedback_window, h))
        if self.coupling == "state_feedback":
            inner1 = self.inner.with_true_state(inner1, jnp.where(mask[:, None], meas, s1))
        env = envelope_merge(env, envelope_of(self.inner.true_state(inner1)))
        new = CPSState(
            inner=inner1,
            quad=quad,
            gust=gust,
            buf=buf,
            hist=hist,
            meas=meas,
            filter_frac=nint / S,
            env=env,
        )
        return new, lab_traj

    def _lab_interval(self, x, x_new, u, w, ref, h, mask):
        """Certified extremes over one lab substep of h s (space frame): the emulated
        quadrotors from lab state x to x_new (A, 3 axes, 3 [p, v, a]) under held command u
        and gust w (A, 3); the reference ref = (p0, v0, a0, p1, v1, a1, jerk) (A, 3) each
        for the simulated deputies (and every deputy under ideal tracking). Module docstring.
        -> (min_sep (), min_chief (A,), max_speed (A,))."""
        n = lambda v: jnp.linalg.norm(v, axis=-1)  # noqa: E731
        qp, fr = self.quad, self.frame
        c, lag = qp.drag, qp.thrust_lag
        pr0, vr0, ar0, pr1, vr1, ar1, jr = ref
        # reference (cubic Hermite): p'' linear in time, so |p''| peaks at an end
        A_r = jnp.maximum(n(ar0), n(ar1))
        V_r = n(vr0) + A_r * h
        J_r = n(jr)
        if self.ideal_tracking:
            emu = jnp.zeros(mask.shape, bool)
            p0, v0, a0, p1, v1, a1 = pr0, vr0, ar0, pr1, vr1, ar1
            V, A, J = V_r, A_r, J_r
        else:
            q0, q1 = x[..., 1], x_new[..., 1]  # lab velocities (A, 3)
            if lag > 0:  # a(t) = u + (a_0 - u) exp(-t / lag): between a_0 and u
                F = jnp.maximum(n(x[..., 2]), n(u)) + n(w)
                e0, e1 = x[..., 2], x_new[..., 2]
                jerk_lag = n(u - x[..., 2]) / lag
            else:  # no lag: the acceleration is u over the substep
                F = n(u) + n(w)
                e0, e1, jerk_lag = u, u, 0.0
            Vq = n(q0) + F * h  # v' = a - c v + w and the drag only slows
            Aq = F + c * Vq
            emu = mask
            p0 = jnp.where(emu[:, None], x[..., 0], pr0)
            v0 = jnp.where(emu[:, None], q0, vr0)
            p1 = jnp.where(emu[:, None], x_new[..., 0], pr1)
            v1 = jnp.where(emu[:, None], q1, vr1)
            a0 = jnp.where(emu[:, None], e0 - c * q0 + w, ar0)
            a1 = jnp.where(emu[:, None], e1 - c * q1 + w, ar1)
            V = jnp.where(emu, Vq, V_r)
            A = jnp.where(emu, Aq, A_r)
            J = jnp.where(emu, jerk_lag + c * Aq, J_r)  # v'' = a' - c v'
        o = jnp.asarray(np.asarray(fr.origin, float), x.dtype)
        k = 1.0 / fr.scale  # lab -> space lengths (the axis permutation keeps norms)
        P = n(p0 - o) + V * h
        st0 = jnp.concatenate([p0 - o, v0], axis=-1) * k
        st1 = jnp.concatenate([p1 - o, v1], axis=-1) * k
        return interval_bounds(st0, a0 * k, st1, a1 * k, h, P * k, V * k, A * k, J * k)

    def envelope(self, prev: CPSState, thrust, state: CPSState) -> Envelope:
        """state_feedback: extremes over every lab substep of the emulated quadrotors (scaled
        to the Hill frame; simulated deputies: the inner plant's substeps) and the tick ends;
        observation coupling: the inner plant's (the lab only forms the measurement)."""
        inner = self.inner.envelope(prev.inner, thrust, state.inner)
        if self.coupling == "observation":
            return inner
        env = state.env
        mask = self._mask(env.min_chief.shape[0])
        lo = lambda a, b: jnp.where(mask, a, jnp.minimum(a, b))  # noqa: E731
        hi = lambda a, b: jnp.where(mask, a, jnp.maximum(a, b))  # noqa: E731
        return Envelope(
            min_sep=env.min_sep,
            min_chief=lo(env.min_chief, inner.min_chief),
            max_speed=hi(env.max_speed, inner.max_speed),
            min_sep_cert=env.min_sep_cert,
            min_chief_cert=lo(env.min_chief_cert, inner.min_chief_cert),
            max_speed_cert=hi(env.max_speed_cert, inner.max_speed_cert),
        )

    def observe(self, state: CPSState) -> jax.Array:
        """Measured (scaled back) state for emulated deputies, the inner observation otherwise."""
        obs = self.inner.observe(state.inner)
        mask = self._mask(obs.shape[0])
        return jnp.where(mask[:, None], state.meas.astype(obs.dtype), obs)

    def lab_state(self, state: CPSState) -> jax.Array:
        """True quadrotor lab states (A, 6): position m, velocity m/s (lab frame)."""
        return jnp.concatenate([state.quad[..., 0], state.quad[..., 1]], axis=-1)
