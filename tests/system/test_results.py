"""What ``run`` writes and ``info`` tells, for this project's systems and for a user's own system of
other FMUs (cosim/results.py, cosim/info.py).

Expected numbers: the same run written as CSV, MAT and Parquet holds the same doubles (the CSV is
exact: shortest round-trip decimals); ``--output-interval 0.01`` keeps rows 0, 10, 20, ... and the
last; ``--signals`` keeps time and the named columns in recording order. The user's system is two
tiny pythonfmu FMUs built here: a constant source (y = 1) into a first-order lag whose step is the
exact discretisation y_k+1 = y_k + (u_k - y_k)(1 - exp(-h/tau)), so with Jacobi (the lag sees the
source's y_k = 1 from t_0) its output is y_k = 1 - exp(-h/tau)^k: analytic, to round-off.
"""
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SOURCE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class UserSource(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.level = 1.0
        self.y = 1.0
        self.register_variable(Real("level", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.y = self.level

    def do_step(self, current_time, step_size):
        self.y = self.level
        return True
'''
LAG = '''
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class UserLag(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau = 0.5
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("tau", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y += (self.u - self.y) * (1.0 - math.exp(-step_size / self.tau))
        return True
'''
SSD = '''<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="user_lag">
  <ssd:System name="user_lag">
    <ssd:Elements>
      <ssd:Component name="source" source="resources/UserSource.fmu">
        <ssd:Connectors><ssd:Connector name="y" kind="output"><ssc:Real /></ssd:Connector></ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="lag" source="resources/UserLag.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real /></ssd:Connector>
          <ssd:Connector name="y" kind="output"><ssc:Real /></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
                  version="1.0" name="lag">
                <ssv:Parameters><ssv:Parameter name="tau"><ssv:Real value="0.25" /></ssv:Parameter></ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="source" startConnector="y" endElement="lag" endConnector="u" />
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="1.0" />
</ssd:SystemStructureDescription>
'''
TAU, STEP = 0.25, 1e-3


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def user_system(tmp_path_factory) -> Path:
    """An SSP folder with the user's two FMUs (built with plain pythonfmu) and the SSD above."""
    folder = tmp_path_factory.mktemp("user") / "system"
    (folder / "resources").mkdir(parents=True)
    scripts = tmp_path_factory.mktemp("scripts")
    for name, code in (("UserSource", SOURCE), ("UserLag", LAG)):
        (scripts / f"{name}.py").write_text(code)
        p = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(scripts / f"{name}.py"),
                            "-d", str(folder / "resources")], capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stdout + p.stderr
    (folder / "SystemStructure.ssd").write_text(SSD)
    return folder


@pytest.fixture(scope="module")
def full(cli, fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run.csv"
    p = cli("run", "-o", out)
    assert p.returncode == 0, p.stderr
    return read_csv(out)


def test_mat_and_parquet_hold_the_same_doubles_as_the_csv(cli, full, tmp_path):
    import pyarrow.parquet as pq
    from scipy.io import loadmat

    header, values = full
    for suffix in (".mat", ".parquet"):
        p = cli("run", "-o", tmp_path / f"run{suffix}")
        assert p.returncode == 0, p.stderr
    mat = loadmat(tmp_path / "run.mat", simplify_cells=True)
    table = pq.read_table(tmp_path / "run.parquet")
    assert table.column_names == header
    for i, name in enumerate(header):
        assert np.array_equal(table.column(name).to_numpy().astype(float), values[:, i]), name
        if name == "time":
            assert np.array_equal(mat["time"], values[:, i])
        else:
            comp, var = name.split(".")
            assert np.array_equal(np.asarray(mat[comp][var], dtype=float), values[:, i]), name
    assert mat["units"]["plant"]["vehicle_speed"] == "m/s"
    assert table.schema.field("plant.vehicle_speed").metadata == {b"unit": b"m/s"}
    assert mat["plant"]["stopped"].dtype == np.uint8          # MATLAB logical, read back by scipy as uint8


def test_output_interval_and_signals_pick_rows_and_columns(cli, full, tmp_path):
    header, values = full
    out = tmp_path / "some.csv"
    p = cli("run", "-o", out, "--output-interval", "0.01", "--signals", "plant.slip,controller.*")
    assert p.returncode == 0, p.stderr
    got_header, got = read_csv(out)
    wanted = ["time", "plant.slip"] + [h for h in header if h.startswith("controller.")]
    assert got_header == wanted
    rows = list(range(0, len(values), 10))
    rows += [len(values) - 1] if rows[-1] != len(values) - 1 else []
    assert np.array_equal(got, values[rows][:, [header.index(h) for h in wanted]])


@pytest.mark.parametrize("interval, words", [("0.0015", "not a whole number of communication steps"),
                                             ("0.0004", "not a whole number")])
def test_an_output_interval_off_the_step_grid_is_refused(cli, interval, words):
    p = cli("run", "--output-interval", interval)
    assert p.returncode == 2 and words in p.stderr, p.stderr


def test_info_lists_components_connections_parameters_and_where_each_is_set(cli, packed):
    p = cli("info", packed["pid-velocity"], "--param", "plant.v0=15", "--json")
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert [c["name"] for c in info["components"]] == ["plant", "reference", "controller"]
    assert {"from": "controller.brake_torque", "to": "plant.brake_torque", "unit": "N.m"} in info["connections"]
    params = {q["name"]: q for q in info["parameters"]}
    assert params["plant.v0"]["set_in"] == "--param" and params["plant.v0"]["value"] == "15"
    assert params["controller.Kp"]["set_in"] == "resources/controller.ssv" and params["controller.Kp"]["value"] == 500.0
    assert params["plant.r1"]["set_in"] == "start" and params["plant.r1"]["range"] == "[0.01, 1]"
    assert params["reference.mode"]["value"] == "velocity"
    assert "plant.slip" in [s["name"] for s in info["signals"]]
    text = cli("info", packed["pid-velocity"]).stdout
    assert "controller.Kp" in text and "resources/controller.ssv" in text and "connections (7)" in text


def test_a_users_own_system_of_other_fmus_runs_and_is_described(cli, user_system, tmp_path):
    out, png = tmp_path / "lag.csv", tmp_path / "lag.png"
    p = cli("run", user_system, "-o", out, "--plot", png)
    assert p.returncode == 0, p.stderr
    assert "\nuser_lag: jacobi, step 1 ms, 1000 steps, stopped by stop time" in p.stdout
    assert "lag.y" in p.stdout and "stopping" not in p.stdout             # its signals, no ABS metrics
    header, values = read_csv(out)
    assert header == ["time", "source.y", "lag.y"]
    k = np.arange(len(values))
    exact = 1.0 - math.exp(-STEP / TAU) ** k
    assert np.max(np.abs(values[:, 2] - exact)) < 1e-12
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = json.loads(cli("info", user_system, "--json").stdout)
    params = {q["name"]: q for q in info["parameters"]}
    assert params["lag.tau"]["value"] == 0.25 and params["lag.tau"]["set_in"] == "SystemStructure.ssd"
    assert params["source.level"]["set_in"] == "start"


def test_a_users_fmus_can_come_from_a_folder_they_name(cli, user_system, tmp_path):
    """An SSP folder without its FMUs, with ``--fmus DIR`` holding them (by file name)."""
    folder = tmp_path / "bare"
    (folder / "resources").mkdir(parents=True)
    (folder / "SystemStructure.ssd").write_text((user_system / "SystemStructure.ssd").read_text())
    p = cli("run", folder, "--fmus", user_system / "resources", "--signals", "lag.y", "--stop-time", "0.5")
    assert p.returncode == 0, p.stderr
    assert "lag.y" in p.stdout and "source.y" not in p.stdout
