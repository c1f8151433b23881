"""`robofish plot cpg` writes the paper's Fig. 3-5 from the FMU."""
from __future__ import annotations

import numpy as np

from robofish_cosim.cli import main
from robofish_cosim.cpg_figures import fig4


def test_plot_cpg_writes_three_figures(tmp_path):
    assert main(["plot", "cpg", "--out", str(tmp_path)]) == 0
    for name in ("fig3_original_cpg.png", "fig4_amplitude_error.png", "fig5_ncpg_sequence.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name


def test_fig4_reports_the_paper_amplitude_error(tmp_path):
    _, error = fig4(tmp_path)
    assert np.isclose(error, 0.053, atol=0.002)
