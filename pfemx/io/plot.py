"""Plot history columns against each other to PNG (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

from .history import read_history

__all__ = ["plot_history"]


def plot_history(csv_path, x: str, ys: list[str] | str, out, *, labels: list[str] | None = None,
                 title: str | None = None) -> Path:
    """Draw ``ys`` against ``x`` from one or more ``history.csv`` files; returns the PNG path.

    ``csv_path`` may be a list of files (one line per file and column), e.g. to compare
    formulations. Unknown columns raise ``KeyError`` naming the columns that exist.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = csv_path if isinstance(csv_path, (list, tuple)) else [csv_path]
    ys = [ys] if isinstance(ys, str) else list(ys)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for i, p in enumerate(paths):
        h = read_history(p)
        for col in [x, *ys]:
            if col not in h:
                raise KeyError(f"column '{col}' not in {p}; columns: {sorted(h)}")
        for y in ys:
            lab = (labels[i] if labels else Path(p).parent.name) + (f": {y}" if len(ys) > 1 else "")
            ax.plot(h[x], h[y], marker="o", ms=3, label=lab)
    ax.set_xlabel(x)
    ax.set_ylabel(ys[0] if len(ys) == 1 else "value")
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out)
    plt.close(fig)
    return out
