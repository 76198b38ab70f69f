"""A light read-only run table for the scorer: numpy columns behind the few DataFrame calls it makes.

A CNN's scorer reads each run's few columns, removes their means and cuts them into windows. Through
pandas that was about a quarter of a worker's time on the default grid (``Table.to_pandas`` per run,
then ~30 ``df[column]`` Series per run at ~30 us each, then a new DataFrame for the bias-removed copy:
docs/scoring.md). :class:`ColumnFrame` holds the columns as numpy arrays straight from Arrow and answers
``len(frame)``, ``name in frame``, ``frame.columns`` and ``frame[name].to_numpy(dtype)``: what
:func:`pipeline.feature_table.featurize_run` asks of a run without its tabular features. Anything else
(the tabular featurizer, map-matching) gets :meth:`ColumnFrame.to_pandas` first.
"""

from __future__ import annotations

from typing import Any, Iterator, Mapping

import numpy as np
import pandas as pd


class Column:
    """One column of a :class:`ColumnFrame`: ``to_numpy`` and the array protocol, as far as the scorer uses a Series."""

    __slots__ = ("values",)

    def __init__(self, values: np.ndarray):
        self.values = values

    def to_numpy(self, dtype: Any = None) -> np.ndarray:
        """The values (no copy when ``dtype`` is theirs already; read-only when they came from Arrow)."""
        return self.values if dtype is None else self.values.astype(dtype, copy=False)

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        return np.array(self.values, dtype=dtype, copy=True) if copy else self.to_numpy(dtype)

    def __len__(self) -> int:
        return len(self.values)


class ColumnFrame:
    """Equal-length named numpy columns, read-only (see the module docstring)."""

    def __init__(self, columns: Mapping[str, np.ndarray]):
        self._data = {str(k): np.asarray(v) for k, v in columns.items()}
        lengths = {len(v) for v in self._data.values()}
        if len(lengths) > 1:
            raise ValueError(f"ColumnFrame: columns of different lengths {sorted(lengths)}")
        self._n = lengths.pop() if lengths else 0

    @classmethod
    def from_arrow(cls, table: Any) -> "ColumnFrame":
        """From a ``pyarrow.Table`` of numeric columns (a run file's), without pandas.

        Arrow's nulls become NaN as ``Table.to_pandas`` makes them for a float column; an integer or
        boolean column with nulls is refused (pandas would have turned it into floats or objects).
        """
        data = {}
        for name, col in zip(table.column_names, table.columns):
            if col.null_count and not pd.api.types.is_float_dtype(col.type.to_pandas_dtype()):
                raise ValueError(f"ColumnFrame: column {name!r} of type {col.type} has nulls")
            data[name] = col.to_numpy()
        return cls(data)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self._data)

    def __len__(self) -> int:
        return self._n

    def __contains__(self, name: object) -> bool:
        return name in self._data

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __getitem__(self, name: str) -> Column:
        try:
            return Column(self._data[name])
        except KeyError:
            raise KeyError(name) from None

    def to_pandas(self) -> pd.DataFrame:
        """The same columns as a DataFrame (what ``Table.to_pandas`` gives for numeric columns)."""
        return pd.DataFrame({k: np.array(v) for k, v in self._data.items()}, copy=False)
