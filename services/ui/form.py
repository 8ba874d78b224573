"""The config form, generated from ``protocol.config.KEYS``: no key is named here.

A checkbox per bool, a combo per key with choices, a spin box per ranged int/float, a line edit
for open-ended numbers (``elevation.min``: empty = automatic). Groups come from
:func:`services.ui.model.form_groups`; every editor carries the key's help, range and default as
its tooltip. Children of a switch (``edl.strength`` under ``edl``) are greyed while it is off.
User edits emit ``changed(name, value)`` (spin boxes once their arrows rest);
:meth:`ConfigForm.set_values` shows the run's values without emitting anything. :class:`ConfigPane`
is the panel's right side: the form, scrolling, under a title and "Reset all to defaults".
"""

from __future__ import annotations

import math
from typing import Any

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QScrollArea,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from protocol import config as cfg
from services.ui.model import Widget, form_groups, format_value, parent_of, widget_kind

INT_MAX = 2**31 - 1
DEBOUNCE_MS = 150


def tooltip(key: cfg.Key) -> str:
    lines = [f"<b>{key.name}</b>: {key.help}"]
    if key.choices:
        lines.append("choices: " + ", ".join(str(c) for c in key.choices))
    elif key.lo is not None or key.hi is not None:
        lines.append(f"range: {key.lo} .. {key.hi}")
    lines.append(f"default: {format_value(key, key.default) or 'automatic'}")
    return "<br>".join(lines)


def _step(key: cfg.Key) -> float:
    mag = abs(float(key.default)) if isinstance(key.default, (int, float)) and math.isfinite(key.default) else 1.0
    step = 10.0 ** (math.floor(math.log10(mag)) - 1) if mag > 0 else 0.1
    return max(1.0, step) if key.kind is int else step


def make_editor(key: cfg.Key) -> QWidget:
    kind = widget_kind(key)
    if kind == Widget.SPIN_INT and (key.hi > INT_MAX or key.lo < -INT_MAX):
        kind = Widget.TEXT
    if kind == Widget.CHECK:
        w = QCheckBox()
    elif kind == Widget.COMBO:
        w = QComboBox()
        for c in key.choices:
            w.addItem(str(c), c)
    elif kind == Widget.SPIN_INT:
        w = QSpinBox()
        w.setRange(int(key.lo), int(key.hi))
        w.setSingleStep(int(_step(key)))
        w.setGroupSeparatorShown(True)
    elif kind == Widget.SPIN_FLOAT:
        w = QDoubleSpinBox()
        step = _step(key)
        w.setDecimals(max(1, min(4, -math.floor(math.log10(step)) + 1)))
        w.setRange(float(key.lo), float(key.hi))
        w.setSingleStep(step)
    else:
        w = QLineEdit()
        w.setPlaceholderText("automatic" if key.kind is float else "")
    if isinstance(w, (QSpinBox, QDoubleSpinBox)):
        w.setKeyboardTracking(False)  # one change per Enter/arrow step, not per keystroke
        w.setAccelerated(True)
    w.setObjectName(f"config:{key.name}")
    w.setToolTip(tooltip(key))
    w.setProperty("kind", kind)
    return w


class ConfigForm(QWidget):
    changed = Signal(str, object)

    def __init__(self, keys: tuple[cfg.Key, ...] = cfg.KEYS, columns: int = 2, parent: QWidget | None = None):
        super().__init__(parent)
        self.keys = {k.name: k for k in keys}
        self.editors: dict[str, QWidget] = {}
        self.labels: dict[str, QLabel] = {}
        self.groups: dict[str, QGroupBox] = {}
        self._setting = False
        self._pending: dict[str, Any] = {}
        self._debounce = QTimer(self)
        self._debounce.setSingleShot(True)
        self._debounce.setInterval(DEBOUNCE_MS)
        self._debounce.timeout.connect(self._flush)
        row = QHBoxLayout(self)
        cols = [QVBoxLayout() for _ in range(columns)]
        heights = [0] * columns
        for title, members in form_groups(keys):
            box = QGroupBox(title)
            form = QFormLayout(box)
            form.setLabelAlignment(Qt.AlignRight)
            form.setFieldGrowthPolicy(QFormLayout.FieldsStayAtSizeHint)
            for key in members:
                ed = make_editor(key)
                ed.setMinimumWidth(140)
                label = QLabel(("    " if parent_of(key, self.keys) else "") + key.name)
                label.setToolTip(ed.toolTip())
                label.setBuddy(ed)
                form.addRow(label, ed)
                self.editors[key.name], self.labels[key.name] = ed, label
                self._connect(key, ed)
            col = heights.index(min(heights))  # the shorter column takes the next group
            cols[col].addWidget(box)
            heights[col] += len(members) + 2
            self.groups[title] = box
        for col in cols:
            col.addStretch(1)
            row.addLayout(col, 1)
        self.set_values(cfg.defaults())

    # ---- user -> run ------------------------------------------------------------------------
    def _connect(self, key: cfg.Key, ed: QWidget) -> None:
        emit = lambda v, n=key.name: None if self._setting else self.changed.emit(n, v)
        if isinstance(ed, QCheckBox):
            ed.toggled.connect(lambda on: (emit(bool(on)), self._grey()))
        elif isinstance(ed, QComboBox):
            ed.activated.connect(lambda i, e=ed: emit(e.itemData(i)))
        elif isinstance(ed, (QSpinBox, QDoubleSpinBox)):
            ed.valueChanged.connect(lambda v, n=key.name: None if self._setting else self._later(n, v))
        else:
            ed.editingFinished.connect(lambda e=ed: emit(e.text().strip() or ("nan" if key.kind is float else "")))

    def _later(self, name: str, value: Any) -> None:
        """Spin boxes: send the last value once the arrows rest for DEBOUNCE_MS (one change, not 30)."""
        self._pending[name] = value
        self._debounce.start()

    def _flush(self) -> None:
        pending, self._pending = self._pending, {}
        for name, value in pending.items():
            self.changed.emit(name, value)

    # ---- run -> form ------------------------------------------------------------------------
    def set_values(self, values: dict[str, Any]) -> None:
        self._setting = True
        try:
            for name, value in values.items():
                ed = self.editors.get(name)
                if ed is None or name in self._pending or (ed.hasFocus() and isinstance(ed, QLineEdit)):
                    continue
                self._show(ed, self.keys[name], value)
        finally:
            self._setting = False
        self._grey()

    @staticmethod
    def _show(ed: QWidget, key: cfg.Key, value: Any) -> None:
        if isinstance(ed, QCheckBox):
            ed.setChecked(bool(value))
        elif isinstance(ed, QComboBox):
            i = ed.findData(value)
            ed.setCurrentIndex(i if i >= 0 else ed.findText(str(value)))
        elif isinstance(ed, (QSpinBox, QDoubleSpinBox)):
            if value is not None:
                ed.setValue(value)
        else:
            ed.setText(format_value(key, value))

    def value(self, name: str) -> Any:
        ed = self.editors[name]
        if isinstance(ed, QCheckBox):
            return ed.isChecked()
        if isinstance(ed, QComboBox):
            return ed.currentData()
        if isinstance(ed, (QSpinBox, QDoubleSpinBox)):
            return ed.value()
        return ed.text()

    def _grey(self) -> None:
        for name, key in self.keys.items():
            parent = parent_of(key, self.keys)
            if parent and parent in self.editors:
                on = self.editors[parent].isChecked()
                self.editors[name].setEnabled(on)
                self.labels[name].setEnabled(on)


class ConfigPane(QWidget):
    """The config form in a scroll area under a title and "Reset all to defaults": user edits emit
    ``changed(name, value)``, the button ``reset_requested``; :meth:`set_values` shows the run's values."""

    changed = Signal(str, object)
    reset_requested = Signal()

    def __init__(self, keys: tuple[cfg.Key, ...] = cfg.KEYS, parent: QWidget | None = None):
        super().__init__(parent)
        self.form = ConfigForm(keys)
        self.form.changed.connect(self.changed.emit)
        scroll = QScrollArea()
        scroll.setWidget(self.form)
        scroll.setWidgetResizable(True)
        v = QVBoxLayout(self)
        v.setContentsMargins(0, 0, 0, 0)
        bar = QHBoxLayout()
        bar.addWidget(QLabel("<b>Runtime config</b> (hover a setting for its help; changes apply at once)"), 1)
        self.defaults_button = QPushButton("Reset all to defaults")
        self.defaults_button.clicked.connect(lambda: self.reset_requested.emit())
        bar.addWidget(self.defaults_button)
        v.addLayout(bar)
        v.addWidget(scroll, 1)

    def set_values(self, values: dict[str, Any]) -> None:
        self.form.set_values(values)
