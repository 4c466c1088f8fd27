"""The run's own model parameters reach every figure that draws thresholds or diameters
(issue 35 item 3): for a run with a non-default ``[model]`` table, the joint-PDF figure, the
diameter figure and the explorer's data draw the same ``Phi_1`` and ``Phi_2`` (and the diameter
figure the same ``rho_s``), and those differ from what the default parameters give, so a figure
that fell back to the defaults fails here.

The numbers compared are the ones the figure code puts into its artists (the threshold lines'
data, found by gid) and the arrays the explorer embeds, not pixels.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.figures.diameter import GID_MIN, clump_sizes_cm
from pipeline.figures.explore import explorer_data
from pipeline.figures.joint_pdf import GID_PHI_1, GID_PHI_2
from pipeline.figures.kinds import make_figure
from pipeline.model import imf, nebula, thresholds
from pipeline.model.constants import KM
from pipeline.model.parameters import DEFAULT_PARAMETERS, ModelParameters
from pipeline.store.reader import SELECTOR_DIMS, open_reader
from pipeline.sweep.runner import run_sweep
from pipeline.sweep.spec import parse_spec
from tests.conftest import FIGURE_RUN

# Every parameter the thresholds or the diameters read, away from its default: We* scales
# Phi_2, phi1_factor Phi_1, threshold_location both, rho_s the diameters.
MODEL_TABLE = """
[model]
We_star = 4.0
phi1_factor = 1.5
threshold_location = "reference"
rho_s = 1.2
"""


@pytest.fixture(scope="module")
def reader(tmp_path_factory, dask_client):
    root = tmp_path_factory.mktemp("run-parameters")
    text = FIGURE_RUN.format(name="fig-model", method="exact", montecarlo="") + MODEL_TABLE
    report = run_sweep(parse_spec(text), root, catalog_dir=root / "catalog", client=dask_client)
    return open_reader(report.store)


def by_gid(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def test_the_run_records_its_non_default_parameters(reader):
    params = reader.model_parameters
    assert params.differences(DEFAULT_PARAMETERS) == (
        "We_star",
        "rho_s",
        "phi1_factor",
        "threshold_location",
    )


def test_joint_pdf_diameter_and_explorer_draw_the_same_thresholds(reader):
    params: ModelParameters = reader.model_parameters
    data = explorer_data(reader)
    p = data.points
    assert len(p["combo"]) > 0
    checked = 0
    for k in range(0, len(p["combo"]), max(1, len(p["combo"]) // 4)):
        if p["over"][k] == "yes":
            continue
        sel = {d: (p[d][k] if d != "threshold" else p["threshold"][k]) for d in SELECTOR_DIMS}
        N = int(p["N_peak"][k])
        c = reader.combination(**sel)
        selectors = {d: [v] for d, v in sel.items()}
        explorer_phi2 = 10.0 ** p["log10_phi2"][k]
        explorer_phi1 = 10.0 ** p["log10_phi1_over_S"][k]

        # joint-PDF at the peak level (its default level)
        joint = make_figure("joint-pdf", reader, {**selectors, "level": [N]}).figure
        (line2,) = by_gid(joint, GID_PHI_2)
        joint_phi2 = float(np.asarray(line2.get_ydata())[0])
        (line1,) = by_gid(joint, GID_PHI_1)
        x, y = np.asarray(line1.get_xdata()), np.asarray(line1.get_ydata())
        joint_phi1 = float(np.median(y / x))

        # diameter: D_min is the diameter of a clump at Phi = Phi_2; back to Phi with rho_s
        diameter = make_figure("diameter", reader, selectors).figure
        (dmin,) = by_gid(diameter, GID_MIN)
        l_km = np.asarray(dmin.get_xdata(), dtype=np.float64)
        at = int(np.argmin(np.abs(l_km - clump_sizes_cm(c, np.array([N]))[0] / KM)))
        D_cm = float(np.asarray(dmin.get_ydata())[at]) * KM
        mass = float(imf.planetesimal_mass(D_cm, params.rho_s))
        rho_g = float(nebula.gas_density(c.region.a_cm, c.F_rho))
        diameter_phi2 = mass / (rho_g * (l_km[at] * KM) ** 3)

        assert joint_phi2 == pytest.approx(explorer_phi2, rel=1e-9)
        assert diameter_phi2 == pytest.approx(explorer_phi2, rel=1e-9)
        assert joint_phi1 == pytest.approx(explorer_phi1, rel=1e-9)
        # ... and they are the run's thresholds, not the defaults'
        a = c.region.a_cm
        own = float(
            thresholds.ram_pressure_threshold(
                N, c.alpha, c.F_rho, c.F_beta, a, c.f_2, params=params
            )
        )
        default = float(thresholds.ram_pressure_threshold(N, c.alpha, c.F_rho, c.F_beta, a, c.f_2))
        assert explorer_phi2 == pytest.approx(own, rel=1e-12)
        assert not np.isclose(own, default, rtol=1e-3)
        default_phi1 = float(thresholds.rotation_threshold_coefficient(N, c.F_rho, a, c.f_1))
        assert not np.isclose(joint_phi1, default_phi1, rtol=1e-3)
        checked += 1
    assert checked >= 2
