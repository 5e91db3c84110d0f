"""The master against mock slaves (plain Python objects, no FMU): sampling conventions and time grid.

Expected values are exact by construction: the mock plant integrates x_{k+1} = x_k + u_k with
y_k = x_k and the mock controller is a pure gain u = 2 y (with feedthrough), so the delay of each
algorithm shows as an exact integer sequence.
"""
from dataclasses import dataclass
from typing import Any

import pytest

from cosim.master import ConfigurationError, Connection, Master


@dataclass
class Var:
    name: str
    type: str
    causality: str


class MockSlave:
    """A slave with Real ports; ``law(state, inputs) -> outputs`` and ``update(state, inputs) -> state``."""

    def __init__(self, inputs, outputs, feedthrough, law, update, state=0.0, booleans=()):
        self.variables = {n: Var(n, "Real", "input") for n in inputs}
        self.variables.update({n: Var(n, "Real", "output") for n in outputs})
        self.variables.update({n: Var(n, "Boolean", "output") for n in booleans})
        self.variables["stop_at"] = Var("stop_at", "Real", "parameter")
        self.inputs = {n: 0.0 for n in inputs}
        self.outputs, self.booleans = list(outputs), list(booleans)
        self.feedthrough, self.law, self.update = feedthrough, law, update
        self.state, self.held, self.dirty = state, None, False
        self.steps, self.calls, self.log = [], [], []
        self.params = {}

    def variable(self, name):
        if name not in self.variables:
            raise KeyError(f"mock has no variable {name!r}")
        return self.variables[name]

    def names(self, causality):
        return [n for n, v in self.variables.items() if v.causality == causality]

    def setup(self, start, stop):
        self.calls.append("setup")

    def set_values(self, values):
        self.params.update(values)

    def enter_initialization(self):
        self.calls.append("enter")

    def exit_initialization(self):
        self.calls.append("exit")
        self.held = self.law(self.state, self.inputs)

    def _values(self):
        if self.dirty and self.feedthrough:
            self.held, self.dirty = self.law(self.state, self.inputs), False
        return self.held

    def getter(self, kind, names):
        if kind == "Boolean":
            return lambda: [self.state >= self.params.get("stop_at", 1e9) for _ in names]
        return lambda: [self._values()[n] for n in names]

    def setter(self, kind, names):
        def set_(values):
            self.inputs.update(zip(names, values))
            self.dirty = True
        return set_

    def stepper(self):
        return self.do_step

    def do_step(self, t, h):
        self.steps.append(t)
        self.state = self.update(self.state, self.inputs)
        self.held = self.law(self.state, self.inputs)
        self.dirty = False

    def close(self):
        self.calls.append("close")


def make_system(algorithm: str, n: int = 6, step: float = 1e-3, **kw: Any) -> tuple[Master, MockSlave, MockSlave]:
    """The mock loop; typed, so that mypy checks MockSlave against cosim.contract.Slave (test_types.py)."""
    plant = MockSlave(["u"], ["y"], False, lambda x, i: {"y": x}, lambda x, i: x + i["u"], state=1.0,
                      booleans=["stopped"])
    ctrl = MockSlave(["y"], ["u"], True, lambda x, i: {"u": 2.0 * i["y"]}, lambda x, i: x)
    master = Master({"plant": plant, "controller": ctrl},
                    [Connection("plant", "y", "controller", "y"), Connection("controller", "u", "plant", "u")],
                    step=step, stop_time=n * step, algorithm=algorithm, **kw)
    return master, plant, ctrl


def test_gauss_seidel_has_no_delay():
    """u_k = 2 y_k applied over step k: x_{k+1} = 3 x_k, so y = 1, 3, 9, 27, ..."""
    master, plant, _ = make_system("gauss-seidel")
    r = master.run()
    assert r.error is None
    assert r.data["plant.y"].tolist() == [3.0 ** k for k in range(7)]
    assert r.data["controller.u"].tolist() == [2.0 * 3.0 ** k for k in range(7)]


def test_jacobi_has_exactly_one_step_of_delay():
    """The plant applies u_{k-1} = 2 y_{k-1} over step k >= 1 (u_0 = 2 y_0 from the initialization):
    x_1 = 3 x_0 and x_{k+1} = x_k + 2 x_{k-1}, so y = 1, 3, 5, 11, 21, 43, 85."""
    master, plant, _ = make_system("jacobi")
    r = master.run()
    assert r.error is None
    assert r.data["plant.y"].tolist() == [1, 3, 5, 11, 21, 43, 85]
    # the recorded torque at t_k is the one applied over [t_k, t_k+1)
    assert r.data["controller.u"].tolist() == [2, 2, 6, 10, 22, 42, 86]


def test_time_grid_is_exact_integer_multiples_of_the_step():
    """t_k = k h computed from the step counter, never summed: with h = 0.1 a sum would give
    0.30000000000000004 at k = 3 and 0.9999999999999999 at k = 10."""
    master, plant, ctrl = make_system("jacobi", n=10, step=0.1)
    r = master.run()
    expected = [k * 0.1 for k in range(11)]
    assert r.data["time"].tolist() == expected
    assert plant.steps == expected[:-1] and ctrl.steps == expected[:-1]


def test_stop_condition_ends_the_run_at_the_first_true_row():
    master, plant, _ = make_system("gauss-seidel", n=100, parameters={"plant": {"stop_at": 27.0}},
                                   stop_when=("plant", "stopped"))
    r = master.run()
    assert r.stopped_by == "plant.stopped"
    assert r.data["plant.y"][-1] == 27.0 and len(r.data) == 4


def test_initialization_order_puts_the_feedthrough_slave_after_its_source():
    master, plant, ctrl = make_system("gauss-seidel")
    assert master.order == ["plant", "controller"]


def test_failure_keeps_rows_and_names_the_slave():
    master, plant, ctrl = make_system("jacobi", n=10)

    def broken(t, h, original=ctrl.do_step):
        if t >= 0.0035:
            raise RuntimeError("controller exploded")
        original(t, h)
    ctrl.do_step = broken  # type: ignore[method-assign]  # the master calls stepper() when it starts
    r = master.run()
    assert r.failed == "controller" and r.error is not None and "controller exploded" in r.error
    # the outputs at t = 4 ms were read before the step from 4 ms failed: rows 0..4 ms are kept
    assert r.data["time"].tolist() == [k * 1e-3 for k in range(5)]


@pytest.mark.parametrize("kwargs, message", [
    (dict(step=0.0), "step = 0.0 is not allowed"),
    (dict(step=-1e-3), "step = -0.001 is not allowed"),
    (dict(stop_time=0.0), "must be greater than start time"),
    (dict(algorithm="euler"), "algorithm 'euler' is not known"),
])
def test_bad_configuration_is_refused(kwargs, message):
    plant = MockSlave(["u"], ["y"], False, lambda x, i: {"y": x}, lambda x, i: x)
    base: dict[str, Any] = dict(step=1e-3, stop_time=1.0)
    base.update(kwargs)
    with pytest.raises(ConfigurationError, match=message.replace("(", r"\(")):
        Master({"plant": plant}, [], **base)


def test_connection_errors_name_the_variable():
    plant = MockSlave(["u"], ["y"], False, lambda x, i: {"y": x}, lambda x, i: x)
    ctrl = MockSlave(["y"], ["u"], True, lambda x, i: {"u": i["y"]}, lambda x, i: x)
    with pytest.raises(ConfigurationError, match="no variable 'speed'"):
        Master({"plant": plant, "controller": ctrl}, [Connection("plant", "speed", "controller", "y")],
               step=1e-3, stop_time=1.0)
    with pytest.raises(ConfigurationError, match="has causality input, not an output"):
        Master({"plant": plant, "controller": ctrl}, [Connection("plant", "u", "controller", "y")],
               step=1e-3, stop_time=1.0)
    with pytest.raises(ConfigurationError, match="algebraic loop"):
        Master({"a": ctrl, "b": MockSlave(["y"], ["u"], True, lambda x, i: {"u": 0.0}, lambda x, i: x)},
               [Connection("a", "u", "b", "y"), Connection("b", "u", "a", "y")], step=1e-3, stop_time=1.0)


def test_every_wiring_problem_is_listed_at_once():
    """cosim.wiring.wiring_problems: the master refuses the system with all of them in one message."""
    plant = MockSlave(["u"], ["y"], False, lambda x, i: {"y": x}, lambda x, i: x, booleans=["stopped"])
    ctrl = MockSlave(["y"], ["u"], True, lambda x, i: {"u": i["y"]}, lambda x, i: x)
    wrong = [Connection("plant", "y", "controller", "y"), Connection("plant", "y", "controller", "y"),
             Connection("plant", "stopped", "plant", "u"), Connection("nowhere", "y", "controller", "y")]
    with pytest.raises(ConfigurationError) as error:
        Master({"plant": plant, "controller": ctrl}, wrong, step=1e-3, stop_time=1.0,
               parameters={"plant": {"nope": 1, "y": 2}})
    message = str(error.value)
    for text in ("controller.y is already driven by plant.y -> controller.y",
                 "type mismatch, Boolean output to Real input", "no component 'nowhere'",
                 "parameter plant.nope: plant has no variable 'nope'",
                 "parameter plant.y has causality output, which cannot be set"):
        assert text in message, (text, message)
    assert "\n" not in message


def test_feedthrough_follows_the_output_dependencies():
    from types import SimpleNamespace as NS

    from cosim.wiring import feedthrough

    u, p, y = NS(valueReference=1, causality="input"), NS(valueReference=2, causality="parameter"), \
        NS(valueReference=3, causality="output")
    md = lambda deps, variables=(u, p, y): NS(modelVariables=list(variables), outputs=[NS(variable=y, dependencies=deps)])
    assert feedthrough(md(None))                  # no dependencies attribute: every input
    assert feedthrough(md([u]))
    assert not feedthrough(md([]))
    assert not feedthrough(md([p]))               # a parameter is not an input
    assert not feedthrough(md(None, (p, y)))      # no inputs at all
