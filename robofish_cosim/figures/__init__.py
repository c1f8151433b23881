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


def write_figure(fig, path, dpi: int = 110, tight: bool = True, quick: bool = False):
    """Lay `fig` out (`tight`: matplotlib's tight_layout; False: the figure's own margins,
    `fixed_margins`), write it to `path` atomically (`outputs.save_figure`; `quick`: a PNG
    by `outputs.quick_png`) and close it, also when writing fails.  Returns the path."""
    from .. import outputs
    try:
        if tight:
            fig.tight_layout()
        return outputs.save_figure(fig, path, dpi=dpi, **({"quick": True} if quick else {}))
    finally:
        pyplot().close(fig)


def fixed_margins(fig, left: float, right: float, bottom: float, top: float, gap: float = 0.0) -> None:
    """Margins in inches (and `gap`, the space between stacked axes, in inches): a layout
    decided once for a figure whose labels are known, at none of tight_layout's cost (a
    third of a run's plotting time)."""
    w, h = fig.get_size_inches()
    rows = max(1, len(fig.axes))
    height = (h - bottom - top - gap * (rows - 1)) / rows
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        hspace=gap / height if rows > 1 else 0.0)
