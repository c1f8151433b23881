"""`robofish plot cpg` (the paper's Fig. 3-5 from the FMU) and `robofish plot swim`."""
from __future__ import annotations

import numpy as np

from robofish_cosim.cli import main
from robofish_cosim.experiments.cpg_tools.paper_figures import fig4


def test_plot_cpg_writes_three_figures(tmp_path):
    assert main(["plot", "cpg", "--out", str(tmp_path)]) == 0
    for name in ("fig3_original_cpg.png", "fig4_amplitude_error.png", "fig5_ncpg_sequence.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name


def test_fig4_reports_the_paper_amplitude_error(tmp_path):
    _, error = fig4(tmp_path)
    assert np.isclose(error, 0.053, atol=0.002)


def test_plot_swim_writes_trajectory_and_speeds(tmp_path):
    assert main(["plot", "swim", "--out", str(tmp_path)]) == 0
    for name in ("swim_trajectory.png", "swim_speeds.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name


def test_body_outline_has_the_fish_length():
    from robofish_cosim.paths import fmu_path
    from robofish_cosim.cosim.body import BodyGeometry, chain_points
    g = BodyGeometry.of_fmu(fmu_path("Pike"))

    def body_points(x, y, psi, theta, geom):
        return chain_points([x], [y], [psi], np.asarray(theta, float)[None, :], geom)[0]
    straight = body_points(1.0, 2.0, np.pi / 2, np.zeros(4), g)
    assert np.allclose(straight[:, 0], 1.0)                       # heading +y: the body lies along x = 1
    assert np.isclose(straight[0, 1] - straight[-1, 1], 0.80, atol=0.01)  # nose to fin tip: a 0.8 m pike
    bent = body_points(0.0, 0.0, 0.0, np.array([0.3, 0.0, 0.0, 0.0]), g)
    seg = np.linalg.norm(np.diff(bent, axis=0), axis=1)
    assert np.allclose(seg, np.linalg.norm(np.diff(straight, axis=0), axis=1))  # links keep their lengths
