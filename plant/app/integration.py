"""One control cycle of the car: the RK4 substeps with the valve lag, and the sample at its end.

Two implementations with one interface, chosen by :class:`plant.app.PlantApp`'s ``kernels``
(:func:`plant.kernels.resolve_kernels`):

- :class:`PureIntegrator`: :class:`plant.simulate.HalfCarPlant` on plain floats; the reference.
- :class:`CompiledIntegrator`: the same arithmetic in one numba call per cycle
  (:mod:`plant.kernels.halfcar`), bit for bit the same sample.

``cycle(inputs, k, cf, cr, i_f, i_r)`` integrates cycle ``k`` (road of the loaded chunk of
:class:`plant.app.inputs.CycleInputs`) from the valve currents ``i_f, i_r`` towards the
targets ``cf, cr`` [A] and returns ``(i_f, i_r, sample)`` at the cycle's end.
"""

from __future__ import annotations

from plant.app.inputs import CycleInputs
from plant.app.valve import ValveLag
from plant.errors import PlantError
from plant.params import VehicleParams
from plant.simulate import HalfCarPlant, PlantSample


class PureIntegrator:
    """The reference: :meth:`HalfCarPlant.advance` per substep, then :meth:`HalfCarPlant.sample`.

    Parameters
    ----------
    params : VehicleParams
    dt_s : float
        Integrator step [s].
    steps_per_cycle : int
    lag : ValveLag
    """

    kernels = "pure"

    def __init__(self, params: VehicleParams, dt_s: float, steps_per_cycle: int, lag: ValveLag) -> None:
        self.plant = HalfCarPlant(params, dt_s=dt_s)
        self.steps_per_cycle = steps_per_cycle
        self._keep, self._mkeep = lag.keep, lag.mean_keep

    def reset(self, q1_m: float, q2_m: float) -> PlantSample:
        """At rest on the road (:meth:`HalfCarPlant.reset`); the sample there."""
        self.plant.reset(q1_m, q2_m)
        return self.plant.sample()

    def restore(self, state, step_count: int, q_m: tuple[float, float], i_a: tuple[float, float]) -> None:
        """Back to a state the car had (:meth:`HalfCarPlant.restore`)."""
        self.plant.restore(state, step_count, q_m, i_a)

    def cycle(self, inputs: CycleInputs, k: int, cf: float, cr: float, i_f: float, i_r: float
              ) -> tuple[float, float, PlantSample]:
        spc = self.steps_per_cycle
        q1, q2 = inputs.q_front_m, inputs.q_rear_m
        j = (k - inputs.start) * spc
        keep, mkeep = self._keep, self._mkeep
        plant = self.plant
        for n in range(spc):
            hf = cf + (i_f - cf) * mkeep
            hr = cr + (i_r - cr) * mkeep
            plant.advance(hf, hr, q1[j + n], q1[j + n + 1], q2[j + n], q2[j + n + 1])
            i_f = cf + (i_f - cf) * keep
            i_r = cr + (i_r - cr) * keep
        return i_f, i_r, plant.sample()


class CompiledIntegrator:
    """:class:`PureIntegrator`'s cycle as one call of :func:`plant.kernels.halfcar.cycle`.

    The state lives in a float64 array between cycles. A state that goes non-finite leaves
    the array at the cycle's start; the cycle is then rerun on the pure path, which raises
    its :class:`plant.errors.SimulationError` (same message). Construction compiles the
    kernel (or loads numba's cache) and runs it once, so no timed cycle pays for it.
    """

    kernels = "compiled"

    def __init__(self, params: VehicleParams, dt_s: float, steps_per_cycle: int, lag: ValveLag) -> None:
        import numpy as np

        from plant.kernels import halfcar

        self._k = halfcar
        self._pure = PureIntegrator(params, dt_s, steps_per_cycle, lag)
        self.plant = self._pure.plant
        self.steps_per_cycle = steps_per_cycle
        self._dt_s = self.plant.dt_s
        self._par = halfcar.constants(params, self._dt_s, lag.keep, lag.mean_keep)
        #: the state, currents and sample outputs (layout plant.kernels.halfcar.OUT_*)
        self.out = self._out = np.zeros(halfcar.N_OUT)
        self._run = halfcar.cycle
        self._warm_up(np)

    def _warm_up(self, np) -> None:
        q = np.zeros(self.steps_per_cycle + 1)
        i = self.plant.params.damper.i_max_a
        self._out[self._k.OUT_I_FRONT] = self._out[self._k.OUT_I_REAR] = i
        self._run(self._par, self._out, q, q, 0, self.steps_per_cycle, i, i)
        self._out[:] = 0.0

    def reset(self, q1_m: float, q2_m: float) -> PlantSample:
        s = self._pure.reset(q1_m, q2_m)
        self._load_plant()
        return s

    def restore(self, state, step_count: int, q_m: tuple[float, float], i_a: tuple[float, float]) -> None:
        self._pure.restore(state, step_count, q_m, i_a)
        self._load_plant()

    def _load_plant(self) -> None:
        # the kernel's array from the pure plant's state (the start of the next cycle)
        h = self._k
        out = self._out
        out[:] = 0.0
        out[h.OUT_STATE:h.OUT_STATE + 8] = self.plant.state
        (out[h.OUT_Q1], out[h.OUT_Q2]), (out[h.OUT_HELD_FRONT], out[h.OUT_HELD_REAR]) = self.plant.held_inputs
        h.sample(self._par, out)  # the sample's outputs there, as cycle() leaves them

    def cycle(self, inputs: CycleInputs, k: int, cf: float, cr: float, i_f: float, i_r: float
              ) -> tuple[float, float, PlantSample]:
        spc = self.steps_per_cycle
        j = (k - inputs.start) * spc
        out = self._out
        out[8] = i_f
        out[9] = i_r
        bad = self._run(self._par, out, inputs.q_front_m_array, inputs.q_rear_m_array, j, spc, cf, cr)
        if bad >= 0:
            self._raise_on_pure(inputs, k, cf, cr, i_f, i_r)
        v = out.tolist()  # the layout of plant.kernels.halfcar: OUT_A3 .. OUT_STOP2 in PlantSample's order
        s = PlantSample((k + 1) * spc * self._dt_s, (v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]),
                        v[14], v[15], v[16], v[17], v[18], v[19], v[20], v[21], v[22], v[23],
                        v[24] != 0.0, v[25] != 0.0, v[26] != 0.0, v[27] != 0.0)
        return v[8], v[9], s

    def _raise_on_pure(self, inputs: CycleInputs, k: int, cf: float, cr: float, i_f: float, i_r: float) -> None:
        v = self._out.tolist()
        h = self._k
        self._pure.restore(tuple(v[:8]), k * self.steps_per_cycle, (v[h.OUT_Q1], v[h.OUT_Q2]),
                           (v[h.OUT_HELD_FRONT], v[h.OUT_HELD_REAR]))
        self._pure.cycle(inputs, k, cf, cr, i_f, i_r)  # raises SimulationError
        raise PlantError(f"cycle {k}: the compiled kernel went non-finite where the pure path did not")
