"""Figures (matplotlib, Agg backend): attainable sets, open-loop comparison, and later sensitivities and μ."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
