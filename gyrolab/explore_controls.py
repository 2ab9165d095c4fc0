"""The explorer's widgets (ipywidgets) wired to a :class:`gyrolab.explore.Explorer`: what
``notebooks/explore.ipynb`` shows.
"""

from __future__ import annotations

import functools
import math
import warnings

from ._lazy import lazy_import
from .errors import GyrolabError
from .explore_panels import draw_allan
from .explore_thermal import ORDER_CHOICES
from .plotting import style_context
from .explore_types import AXES, FIT_CHOICES, SLIDERS, TAU_GRIDS, TERMS

widgets = lazy_import("ipywidgets")  # only the interactive notebook's Controls need it

__all__ = ["Controls"]


@functools.cache  # the backend is put back once, after the one import that changes it
def _ipympl_backend():
    """ipympl's backend module (the zoomable Allan panel; the [lab] extra), imported without its side effect.

    Importing ipympl selects its backend for pyplot (``matplotlib.use``), which would turn every later pyplot
    figure of the reader's kernel into a widget (and, in the tests, every later figure's toolbar warns); the
    backend chosen before (the notebook's inline one, or none yet) is put back.
    """
    import sys

    import matplotlib
    from matplotlib import rcsetup

    before = matplotlib.rcParams._get_backend_or_none()  # None: not chosen yet
    import ipympl.backend_nbagg as backend

    if before is not None:
        matplotlib.use(before)
    elif "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].switch_backend(rcsetup._auto_backend_sentinel)
    else:  # matplotlib.use cannot set "not chosen yet" back (it keeps a backend once one is set)
        dict.__setitem__(matplotlib.rcParams, "backend", rcsetup._auto_backend_sentinel)
    return backend


class Controls:
    """The explorer's widgets wired to an :class:`gyrolab.explore.Explorer`: what ``notebooks/explore.ipynb`` shows.

    Each widget changes one setting through :meth:`gyrolab.explore.Explorer.apply`. After every
    change the widgets are set back to the explorer's settings (without a
    second redraw), so they never disagree with the panels: a refused change
    (an empty term selection, say) snaps its widget back and the status line
    says why; a change of log re-derives Q and R and moves their sliders.
    Q and R sliders are logarithmic (:data:`SLIDERS`).

    Parameters
    ----------
    explorer : gyrolab.explore.Explorer
    panels : gyrolab.explore.Panels
        From :meth:`gyrolab.explore.Explorer.draw`; redrawn in place.
    dpi : float
        Resolution of the panels. [dots per inch]
    png : bytes, optional
        The image shown first; default the panels as they are.
    zoomable : bool
        Also show the Allan panel as a live matplotlib widget (ipympl): zoom and pan with its
        toolbar, the cursor's tau and sigma read out under it; redrawn in place with every change.
    thermal : bool
        Also show the temperature view of the current log and axis (:meth:`gyrolab.explore.Explorer.thermal`:
        bias vs temperature with the fit, the Allan deviation raw and compensated, the dynamic Allan
        deviation), with its order control; redrawn when the log, the axis or the order changes.

    Attributes
    ----------
    widgets : dict of str -> ipywidgets widget
        One per setting: log, axis, fit_method, q, r, taus, per_decade, terms, and thermal_order with
        `thermal`.
    from_fit : ipywidgets.Button
        Sets Q and R to :meth:`gyrolab.explore.Explorer.identified_qr`.
    status : ipywidgets.Label
        What the last change did.
    image : ipywidgets.Image
        The panels.
    allan : ipympl Canvas or None
        The zoomable Allan panel (None without `zoomable`).
    numbers : ipywidgets.HTML
        The current view's numbers (:meth:`gyrolab.explore.Explorer.numbers`), formatted; redrawn with the panels.
    thermal_panels : gyrolab.explore.ThermalPanels or None
        The temperature view's figure (None without `thermal`).
    thermal_image : ipywidgets.Image or None
        It, rendered; hidden when the view has a message (the numbers then hold that one line).
    thermal_numbers : ipywidgets.HTML or None
        Its numbers (:meth:`gyrolab.explore.Explorer.thermal_numbers`), or its one-line message.
    ui : ipywidgets.VBox
        Everything, laid out, to ``display``.
    """

    def __init__(self, explorer, panels, *, dpi=80, png=None, zoomable=True, thermal=True):
        self.explorer, self.panels, self.dpi = explorer, panels, dpi
        s = explorer.settings
        wide = widgets.Layout(width="640px")  # a track of ~420 px: ~40 px per decade of Q
        label = {"description_width": "80px"}

        def log_slider(name, description):
            low, high, step = SLIDERS[name]
            return widgets.FloatLogSlider(value=getattr(s, name), base=10, min=low, max=high, step=step,
                                          description=description, readout_format=".2e",
                                          continuous_update=False, layout=wide, style=label)

        self.widgets = {
            "log": widgets.Dropdown(options=list(explorer.logs), value=s.log, description="log"),
            "axis": widgets.Dropdown(options=list(AXES), value=s.axis, description="axis"),
            "fit_method": widgets.Dropdown(options=list(FIT_CHOICES), value=s.fit_method, description="fit"),
            "q": log_slider("q", "Q [(°/s)²]"),
            "r": log_slider("r", "R [(°/s)²]"),
            "taus": widgets.Dropdown(options=list(TAU_GRIDS), value=s.taus, description="tau grid"),
            "per_decade": widgets.IntSlider(value=s.per_decade, min=3, max=30, description="per decade",
                                            continuous_update=False),
            "terms": widgets.SelectMultiple(options=list(TERMS), value=s.terms, rows=len(TERMS),
                                            description="terms"),
        }
        if thermal:
            self.widgets["thermal_order"] = widgets.Dropdown(
                options=[(str(o), o) for o in ORDER_CHOICES], value=s.thermal_order, description="order")
        self.from_fit = widgets.Button(description="Q, R from the fit")
        self.status = widgets.Label()
        self._holding = False  # True while the widgets are set from the settings: no redraw
        self._show_settings()  # Q or R off the sliders' default scale widen it
        self.image = widgets.Image(value=png if png is not None else panels.png(dpi=dpi), format="png")
        self.numbers = widgets.HTML(value=explorer.numbers_html())  # follows every change
        self.allan, self._allan_artists = (self._zoomable_allan() if zoomable else None), None
        if self.allan is not None:
            self._draw_allan()
        self.thermal_panels = self.thermal_image = self.thermal_numbers = None
        if thermal:
            self.thermal_panels = explorer.draw_thermal()
            self.thermal_image = widgets.Image(value=self.thermal_panels.png(dpi=dpi), format="png")
            self.thermal_numbers = widgets.HTML()
            self._show_thermal(None)
        for name, w in self.widgets.items():
            w.observe(lambda change, name=name: self.change(**{name: change["new"]}), names="value")
        self.from_fit.on_click(lambda _button: self.set_from_fit())
        w = self.widgets
        self.ui = widgets.VBox([
            widgets.HBox([w["log"], w["axis"], w["fit_method"]]),
            widgets.HBox([w["q"], self.from_fit]),
            w["r"],
            widgets.HBox([w["taus"], w["per_decade"], w["terms"]]),
            self.status,
            self.image,
            *([widgets.HTML("<b>The Allan panel, zoomable</b> (toolbar: zoom, pan, home; the cursor's tau "
                            "and sigma are read out below it)"), self.allan] if self.allan is not None else []),
            self.numbers,
            *([widgets.HTML("<b>The temperature view</b> of the log and axis above (bias vs temperature with "
                            "the fitted polynomial, the Allan deviation raw and with bias(T) removed, the "
                            "dynamic Allan deviation); order: chosen by BIC (auto) or fixed"),
               w["thermal_order"], self.thermal_image, self.thermal_numbers] if thermal else []),
        ])

    def change(self, **changes):
        """Apply a change as a widget would: redraw, report, and show the settings in the widgets.

        Returns
        -------
        Redraw
            What :meth:`gyrolab.explore.Explorer.apply` returned (None while the widgets are
            being set from the settings).
        """
        if self._holding:
            return None
        done = self.explorer.apply(self.panels, dpi=self.dpi, thermal_panels=self.thermal_panels, **changes)
        self._show_settings()
        self.status.value = done.status
        if done.png is not None:
            self.image.value = done.png
        self.numbers.value = self.explorer.numbers_html()
        if done.thermal_png is not None:
            self._show_thermal(done.thermal_png)
        if self.allan is not None:
            self._draw_allan()
        return done

    def _show_thermal(self, png):
        """The temperature view's figure and numbers; a view with a message shows that one line only."""
        if png is not None:
            self.thermal_image.value = png
        self.thermal_image.layout.display = "none" if self.explorer.thermal().message is not None else None
        self.thermal_numbers.value = self.explorer.thermal_numbers_html()

    def _zoomable_allan(self):
        """A figure of its own for the Allan panel, shown as an ipympl widget (not through pyplot)."""
        from matplotlib.figure import Figure

        with style_context():
            fig = Figure(figsize=(7.0, 4.2), layout="constrained")
            fig.add_subplot()
        with warnings.catch_warnings():
            # ipympl 0.10's toolbar hands traitlets an argument it does not take: its own deprecation,
            # which nothing a reader does can change
            warnings.filterwarnings("ignore", r"Passing unrecognized arguments to super\(Toolbar\)",
                                    DeprecationWarning)
            canvas = _ipympl_backend().new_figure_manager_given_figure(id(fig), fig).canvas
        canvas.header_visible = False
        canvas.toolbar_position = "top"  # on the left it covers the y axis' label
        return canvas

    def _draw_allan(self):
        ax = self.allan.figure.axes[0]
        self._allan_artists = draw_allan(ax, self.explorer.view(), artists=self._allan_artists)
        self.allan.draw_idle()

    def set_from_fit(self):
        """Set Q and R from the noise terms identified on the current log (the button)."""
        try:
            q, r = self.explorer.identified_qr()
        except GyrolabError as exc:  # shown to the user; the sliders stay where they are
            self.status.value = f"not changed: {exc}"
            return None
        return self.change(q=q, r=r)

    def _show_settings(self):
        s = self.explorer.settings
        self._holding = True
        try:
            for name, w in self.widgets.items():
                value = getattr(s, name)
                if name in SLIDERS:  # a value off the slider's scale widens it rather than being clipped
                    w.min = min(w.min, math.floor(math.log10(value)))
                    w.max = max(w.max, math.ceil(math.log10(value)))
                if w.value != value:
                    w.value = value
        finally:
            self._holding = False
