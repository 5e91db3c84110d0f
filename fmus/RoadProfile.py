"""RoadProfile: the road under the wheel along the distance travelled (or time), as an FMI 2.0 and 3.0
co-simulation FMU. A thin adapter over ``plant.road.Road``; only classes are imported here
(docs/PYTHONFMU.md#stray-decref).

Input ``distance`` (the plant's), outputs ``road_factor`` (to the plant and the reference) and
``segment``, with direct feedthrough: the road at t_k is that of the distance at t_k. A profile along
time needs no input: its outputs are brought to the new time after every step.
"""
from abs_cosim_fmi import SampledModel, Var, plant_parameter_vars

from plant.road import OUTPUTS, ROAD_PARAMETERS, Road


class RoadProfile(SampledModel):
    DESCRIPTION = ("road profile: the surface under the wheel (dry, wet, snow, ice, scaled) along the "
                   "distance travelled or time, steps or ramps")
    CORE = Road
    INPUT_NAMES = ("distance",)
    VARIABLES = (
        Var("distance", "input", 0.0, "m", "distance travelled by the car (the plant's distance)"),
        Var("road_factor", "output", 1.0, "1", OUTPUTS["road_factor"][1]),
        Var("segment", "output", 1, "", OUTPUTS["segment"][1]),
        *plant_parameter_vars(ROAD_PARAMETERS),
    )

    def compute(self):
        # the communication point the outputs are for: where the previous step ended, t_(k-1) + h in
        # doubles (0 before the first step); the host's own t_k arrives only with the next step
        self.core.evaluate(self.distance, self._next_point or 0.0)

    def stepped(self, current_time, step_size):
        super().stepped(current_time, step_size)
        if self.core.profile.position == "time":
            self._refresh()
