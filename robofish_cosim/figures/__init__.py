"""Figures drawn from arrays or traces: swimming (`swim`), plots of a run (`run_plots`, with the
servos' panel `servo_panel` and the phases' marks `phase_marks`) and of a sweep (`sweep_plots`),
the animation (`animate`), the trace's 3D scene drawn off-screen (`scene_render`), DQN's
training curve (`training`).  Everything draws off-screen (`pyplot`)."""


def pyplot():
    """matplotlib.pyplot on the off-screen Agg backend: figures are written to files, never
    shown, so that every command works on a machine without a display."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def write_figure(fig, path, dpi: int = 110):
    """Lay `fig` out, write it to `path` atomically (`outputs.save_figure`) and close it,
    also when writing fails.  Returns the path."""
    from ..outputs import save_figure
    try:
        fig.tight_layout()
        return save_figure(fig, path, dpi=dpi)
    finally:
        pyplot().close(fig)
