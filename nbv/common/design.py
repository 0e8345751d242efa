"""The method's design choices that are parameters, as files record them (docs/ablations.md).

Five choices of docs/method.md are parameters of ``params.yaml``:

================  =======================  ===========  ======================================
setting           parameter                implied      what it changes
================  =======================  ===========  ======================================
``map_fov_deg``   ``samples.map_fov_deg``  [108, 99]    the utility map's field of view (h, v)
``map_step_deg``  ``samples.map_step_deg`` 0.9          its angular step (110 x 120 rays)
``lookahead``     ``samples.lookahead``    2            the label: OracleDepthK, K moves ahead
``input_size``    ``samples.input_size``   64           the networks' input side
``partition``     ``train.partition``      triangles    CNN4D/CNN5D inputs, BaseGain
================  =======================  ===========  ======================================

Every file that depends on a setting (samples files, shards, checkpoints) records it
in its attributes, but only where it differs from the *implied* value: the one every
file of the current schemas was made with before the setting became a parameter. A
file that does not record a setting therefore has its implied value, and at the
defaults of ``params.yaml`` (the implied values) the files are byte for byte those of
earlier versions. The defaults themselves live in ``params.yaml`` only; a test pins
them to ``IMPLIED``.

Readers compare a file's settings (``of``) with the ones the parameters give and
refuse a difference with an error naming the parameter (``differences``).
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

KEYS = {"map_fov_deg": "samples.map_fov_deg", "map_step_deg": "samples.map_step_deg",
        "lookahead": "samples.lookahead", "input_size": "samples.input_size",
        "partition": "train.partition"}
"""Each setting's key in ``params.yaml``."""

IMPLIED = {"map_fov_deg": (108.0, 99.0), "map_step_deg": 0.9, "lookahead": 2,
           "input_size": 64, "partition": "triangles"}
"""The value of a setting that a file does not record (see the module docstring)."""

DATA_SETTINGS = ("map_fov_deg", "map_step_deg", "lookahead", "input_size")
"""The settings of the samples stage: every samples file and shard has them."""


def _plain(name: str, value: Any) -> Any:
    """A setting's value as Python data: a float tuple, a float, an int or a str
    (from params, an HDF5 attribute, a numpy scalar or JSON)."""
    if name == "map_fov_deg":
        return tuple(float(x) for x in value)
    if name == "map_step_deg":
        return float(value)
    if name in ("lookahead", "input_size"):
        return int(value)
    return value.decode() if isinstance(value, bytes) else str(value)


def data_settings(samples) -> dict[str, Any]:
    """The data settings (``DATA_SETTINGS``) of the ``samples`` section of params.yaml."""
    return {name: _plain(name, getattr(samples, name)) for name in DATA_SETTINGS}


def settings(samples, partition: str) -> dict[str, Any]:
    """Every setting: the ``samples`` section's and ``train.partition``."""
    return {**data_settings(samples), "partition": _plain("partition", partition)}


def recorded(values: Mapping[str, Any]) -> dict[str, Any]:
    """The settings of ``values`` that differ from their implied value, JSON- and
    HDF5-ready (tuples as lists): what a file writes into its attributes."""
    out = {}
    for name, value in values.items():
        v = _plain(name, value)
        if v != IMPLIED[name]:
            out[name] = list(v) if isinstance(v, tuple) else v
    return out


def of(attrs: Mapping[str, Any], names: Iterable[str] = DATA_SETTINGS) -> dict[str, Any]:
    """The settings ``names`` a file was made with, from its attributes: the value it
    records, else the implied one."""
    return {n: _plain(n, attrs[n]) if n in attrs else IMPLIED[n] for n in names}


def differences(found: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    """One line per setting of ``wanted`` whose value in ``found`` differs, naming
    the parameter: ``samples.lookahead: 3 in the file, 2 in the parameters``."""
    return [f"{KEYS[n]}: {_show(found[n])} in the file, {_show(wanted[n])} in the parameters"
            for n in wanted if _plain(n, found[n]) != _plain(n, wanted[n])]


def _show(value: Any) -> str:
    return str(list(value)) if isinstance(value, (tuple, list)) else str(value)
