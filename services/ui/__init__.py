"""The desktop control panel (`pcvr ui`): the only package that may import Qt (PySide6).

- :mod:`services.ui.model`: ``PanelModel``, plain Python over the socket API client (no Qt), and
  the form description generated from ``protocol.config.KEYS``.
- :mod:`services.ui.fmt`: the panel's text (numbers, uptimes, the percentile table), no Qt.
- :mod:`services.ui.worker`: runs API requests on one worker thread, results back on the GUI thread.
- :mod:`services.ui.form`: the config form (a widget per key, grouped, help as tooltips) and
  ``ConfigPane``, the form with its title and reset button.
- :mod:`services.ui.connection`: ``ConnectionBox``, the run and its services, and Reconnect.
- :mod:`services.ui.stats`: ``StatsBox``, the latest frame stats and the frame-time plot.
- :mod:`services.ui.sparkline`: a small custom-painted frame-time plot.
- :mod:`services.ui.actions`: a widget per action (head paths, screenshots, measuring, shutdown).
- :mod:`services.ui.panel`: ``ControlPanel``, the main window: composes the boxes, turns their
  signals into model calls, and polls.
- :mod:`services.ui.app`: ``main(model, screenshot=None)``, the window or one offscreen PNG.

Importing this package (or the model) imports no Qt; the Qt modules do.
"""
