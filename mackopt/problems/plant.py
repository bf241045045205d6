"""The ``[plant]`` table: an LFT plant file (``lft = "plant.npz"``, its named channels) or a
ROM set (``romset = "set.npz"``, the set-up and the chosen sensors) made into the paper's
noise-amplifier plant.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mackopt._npz import NpzCheck
from mackopt.errors import PlantError
from mackopt.formats.romset import RomSet
from mackopt.problems.schema import (
    CHANNEL_KEYS,
    PLANT_KEYS,
    SETUPS,
    ParseContext,
    get_names,
    get_signals,
    get_str,
    suggest,
)
from mackopt.synthesis.plant import LFTPlant, romset_plant

__all__ = [
    "parse_plant",
    "npz_names",
    "parse_romset",
    "romset_sensors",
]


def parse_plant(ctx: ParseContext, data: Mapping[str, Any]) -> LFTPlant:
    if "plant" not in data:
        raise ctx.error("[plant]", "required table missing")
    t = ctx.table(data["plant"], "[plant]")
    where = "[plant]"
    ctx.check_keys(t, PLANT_KEYS, where)
    has_lft, has_rom = "lft" in t, "romset" in t
    if has_lft == has_rom:
        raise ctx.error(
            where,
            "give exactly one of 'lft' (an LFT plant .npz) and 'romset' (a ROM-set .npz)",
        )
    if has_lft:
        for key in ("setup", "sensors"):
            if key in t:
                raise ctx.error(f"{where}.{key}", "only used with 'romset' plants")
        path = ctx.resolve(get_str(ctx, t, "lft", where))
        try:
            plant = LFTPlant.from_npz(path)
            w_names, z_names = npz_names(path)
        except PlantError as exc:
            raise ctx.error(f"{where}.lft", str(exc)) from None
        w_names = get_names(ctx, t, "w_names", where, plant.nw) or w_names
        z_names = get_names(ctx, t, "z_names", where, plant.nz) or z_names
        if w_names or z_names:
            try:
                plant = LFTPlant(
                    **plant.matrices(),
                    w_names=list(w_names or []),
                    z_names=list(z_names or []),
                )
            except PlantError as exc:
                raise ctx.error(f"{where}.lft", f"plant file {path}: {exc}") from None
    else:
        for key in ("w_names", "z_names"):
            if key in t:
                raise ctx.error(f"{where}.{key}", "only used with 'lft' plants")
        plant = parse_romset(ctx, t, where)
    channels = t.get("channels", {})
    chans = ctx.table(channels, f"{where}.channels")
    for name, spec in chans.items():
        cw = f"[plant.channels.{name}]"
        spec = ctx.table(spec, cw)
        ctx.check_keys(spec, CHANNEL_KEYS, cw)
        if name == "P":
            raise ctx.error(cw, "channel 'P' (all w to all z) is built in and cannot be redefined")
        if name in plant.channels:
            raise ctx.error(cw, f"channel {name!r} is already defined by the plant")
        sig = {}
        for key, names, n in (("w", plant.w_names, plant.nw), ("z", plant.z_names, plant.nz)):
            if key not in spec:
                raise ctx.error(f"{cw}.{key}", "required key missing")
            sig[key] = get_signals(ctx, spec[key], f"{cw}.{key}", names, n)
        try:
            plant.add_channel(name, sig["w"], sig["z"])
        except PlantError as exc:  # pragma: no cover - get_signals validates first
            raise ctx.error(cw, str(exc)) from None
    return plant


def npz_names(path: Path) -> tuple[list[str] | None, list[str] | None]:
    """Optional ``w_names``/``z_names`` name arrays stored in an LFT plant file.

    Parameters
    ----------
    path
        The plant file.

    Returns
    -------
    tuple
        ``(w_names, z_names)``, each None when the file has no such array.

    Raises
    ------
    PlantError
        An unreadable file, or names that are not a 1-D text array of distinct names.
    """
    check = NpzCheck.read(path, PlantError, "plant file")
    w, z = (check.names(k) if k in check else None for k in ("w_names", "z_names"))
    return w, z


def parse_romset(ctx: ParseContext, t: Mapping, where: str) -> LFTPlant:
    path = ctx.resolve(get_str(ctx, t, "romset", where))
    setup = get_str(ctx, t, "setup", where, None, choices=SETUPS)
    sensors = None
    if "sensors" in t:
        v = t["sensors"]
        if not isinstance(v, list) or not v or not all(isinstance(s, str) for s in v):
            raise ctx.error(f"{where}.sensors", "expected a non-empty array of sensor names")
        sensors = list(v)
    if not path.exists():
        raise ctx.error(f"{where}.romset", f"ROM-set file {path} does not exist")
    try:
        rs = RomSet.load(path)
    except (PlantError, ValueError, OSError, KeyError) as exc:
        raise ctx.error(f"{where}.romset", f"cannot load {path}: {exc}") from None
    if setup is not None and setup != getattr(rs, "setup", setup):
        try:
            rs = dataclasses.replace(rs, setup=setup)
        except (ValueError, TypeError) as exc:
            raise ctx.error(f"{where}.setup", f"cannot use {path} as {setup}: {exc}") from None
    known = romset_sensors(rs)
    if sensors is not None and known is not None:
        for s in sensors:
            if s not in known:
                raise ctx.error(
                    f"{where}.sensors",
                    f"unknown sensor {s!r}{suggest(s, known)}; the ROM set has {', '.join(known)}",
                )
    try:
        plant = romset_plant(rs, sensors=sensors)
        ctx.romset = rs.subset(sensors) if sensors is not None else rs
        ctx.romset_all = rs
        return plant
    except (PlantError, ValueError, KeyError) as exc:
        key = f"{where}.sensors" if sensors is not None else f"{where}.romset"
        raise ctx.error(key, str(exc)) from None


def romset_sensors(rs: Any) -> list[str] | None:
    for attr in ("sensors", "sensor_names"):
        v = getattr(rs, attr, None)
        if isinstance(v, (list, tuple)) and all(isinstance(s, str) for s in v):
            return list(v)
    return None
