"""Results on disk: field time series (ParaView), ``history.csv``, ``summary.json``, plots."""

from .fields import FieldSeries, read_last_snapshot, read_snapshot, snapshot_times
from .history import HistoryWriter, read_history
from .plot import plot_history

__all__ = ["FieldSeries", "HistoryWriter", "plot_history", "read_history", "read_last_snapshot", "read_snapshot",
           "snapshot_times"]
