"""Plotly figures as plain JSON: what plotly.js draws, without plotly.graph_objects' validation.

``plotly.graph_objects`` validates every property as it is set and deep-copies on the way out: a
patient page's five figures took about 100 ms of a 150-ms request that way. The pages build the
same JSON (the figure reference of plotly.js, https://plotly.com/javascript/reference/) as dicts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def trace(kind: str, **properties: Any) -> dict[str, Any]:
    """One trace of plotly.js type ``kind`` (``scatter``, ``scatter3d``, ``mesh3d``) with its properties."""
    return {"type": kind, **properties}


@dataclass
class Figure:
    """A figure's ``data`` (its traces) and ``layout``, as plotly.js reads them."""

    data: list[dict[str, Any]] = field(default_factory=list)
    layout: dict[str, Any] = field(default_factory=dict)

    def add_trace(self, item: dict[str, Any]) -> None:
        self.data.append(item)

    def add_hrect(self, y0: float, y1: float, *, colour: str, text: str) -> None:
        """A band across the plot from ``y0`` to ``y1``, labelled at its top left (plotly.py's ``add_hrect``)."""
        self.layout.setdefault("shapes", []).append(
            {
                "type": "rect",
                "xref": "x domain",
                "x0": 0,
                "x1": 1,
                "yref": "y",
                "y0": y0,
                "y1": y1,
                "fillcolor": colour,
                "opacity": 0.1,
                "line": {"width": 0},
                "layer": "below",
            }
        )
        self.layout.setdefault("annotations", []).append(
            {
                "text": text,
                "xref": "x domain",
                "x": 0,
                "xanchor": "left",
                "yref": "y",
                "y": y1,
                "yanchor": "top",
                "showarrow": False,
            }
        )


def _plain(value: Any) -> Any:
    """numpy values as JSON: arrays as lists, a value that is not finite as ``null`` (plotly.js leaves a gap)."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return np.where(np.isfinite(value), value, None).tolist()
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


def to_json(figure: Figure) -> str:
    """The figure as JSON safe to embed in a ``<script type="application/json">`` element."""
    text = json.dumps({"data": figure.data, "layout": figure.layout}, default=_plain, allow_nan=False)
    return text.replace("</", "<\\/")
