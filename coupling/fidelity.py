"""Fidelity presets, ``scene.fidelity = "draft" | "standard" | "reference"``.

A preset sets a few costly keys of ``[fluid]`` and ``[structure]`` (never the scene's own
geometry or ``fluid.dx``) to a point measured on the error-cost front of
``benchmarks/tradeoff.py`` (README "Choosing fidelity").  It is applied to the parsed TOML
before the scene is built, so every key it sets is validated like the file.  A key the scene
gives itself (in the file or by ``--set``) keeps the scene's value; ``FidelityRecord`` lists
both kinds, and ``config.resolved.toml`` shows them as comments under ``[scene]``.  A preset
only touches tables the scene declares: it never adds a ``[fluid]`` or ``[structure]`` process.
``standard`` writes today's defaults explicitly, so no preset and ``standard`` run the same.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

from .schema import ConfigError

#: preset -> {dotted key: value}; keys under tables the scene does not declare are skipped
PRESETS: dict[str, dict[str, object]] = {
    "draft": {
        "fluid.laplacian": "morris",
        "fluid.h_over_dx": 1.5,        # 1.3 is cheaper but fails the coarse dam break's wall impact
        "fluid.pressure_solver.tolerance": 1e-4,
        "fluid.shifting.enabled": True,
        "structure.newton_tolerance": 1e-6,
    },
    "standard": {
        "fluid.laplacian": "full_inverse",
        "fluid.h_over_dx": 1.5,
        "fluid.pressure_solver.tolerance": 1e-6,
        "fluid.shifting.enabled": True,
        "structure.newton_tolerance": 1e-8,
    },
    "reference": {
        "fluid.laplacian": "full_inverse",
        "fluid.h_over_dx": 1.5,
        "fluid.pressure_solver.tolerance": 1e-8,
        "fluid.shifting.enabled": True,
        "structure.newton_tolerance": 1e-10,
    },
}


@dataclass(frozen=True)
class FidelityRecord:
    """What a preset did to a scene: ``set`` the keys it gave (dotted key -> value),
    ``kept`` the keys the scene gave itself (dotted key -> (preset value, scene value))."""
    preset: str
    set: dict
    kept: dict

    def comments(self) -> list[str]:
        """The lines ``config.resolved.toml`` carries under ``[scene]``."""
        out = [f"fidelity {self.preset!r} set: " + (", ".join(
            f"{k} = {v!r}" for k, v in self.set.items()) or "nothing (no table it names)")]
        for k, (pv, sv) in self.kept.items():
            out.append(f"fidelity {self.preset!r}: the scene's {k} = {sv!r} overrides the "
                       f"preset's {pv!r}")
        return out


def apply_fidelity(data: dict) -> tuple[dict, FidelityRecord | None]:
    """``data`` (parsed TOML) with the preset of ``scene.fidelity`` written into the keys the
    scene leaves unset, and the record of it; ``data`` itself is not changed."""
    name = data.get("scene", {}).get("fidelity") if isinstance(data.get("scene"), dict) else None
    if name is None:
        return data, None
    if name not in PRESETS:
        raise ConfigError(f"scene.fidelity: {name!r} is not a preset; choose one of "
                          f"{list(PRESETS)}")
    data = copy.deepcopy(data)
    done, kept = {}, {}
    for key, value in PRESETS[name].items():
        *head, last = key.split(".")
        if not isinstance(data.get(head[0]), dict):
            continue                    # the scene models no such part
        node = data
        for part in head:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{'.'.join(head)}: expected a table for fidelity "
                                  f"{name!r}'s {key}, got {node!r}")
        if last in node:
            kept[key] = (value, node[last])
        else:
            node[last] = value
            done[key] = value
    return data, FidelityRecord(preset=name, set=done, kept=kept)


def describe_presets() -> list[str]:
    """One line per preset for ``--describe``: the keys it sets."""
    return [f"{name}: " + ", ".join(f"{k} = {v!r}" for k, v in keys.items())
            for name, keys in PRESETS.items()]
