"""The config sections, who reads them, and the strict key check.

A key that no reader knows is a typo until proven otherwise: it fails with one line
naming the file (and "via --set" when it came from the command line), the key and the
nearest valid key::

    unknown config key link.slave_prot (configs/default.toml via --set); did you mean
    link.slave_port?

A *registry* maps each section name to its :class:`SectionSpec`: the side that reads it
and its reader classes (real imports). This module holds the common sections
(:data:`COMMON_SECTIONS`) and the *names* of the sections that one site alone reads
(:data:`SITE_SECTIONS`); each site builds its own registry with :func:`site_registry`
and its readers (``master/sections.py``, ``slave/sections.py``), so ``common`` imports
neither site. A site checks the keys of the common sections and of its own; the other
site's sections are known by name only (a typo in a section *name* fails on both sides),
their keys are the other process's to check. :func:`combine` joins the two sites'
registries for a check of every key (``python -m quadtele.check_config``). Each reader's
keys come from its dataclass fields (:func:`common.config.schema.config_keys`). See
design §12.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Final

from common.config.loader import ConfigError, ConfigFile
from common.config.schema import config_keys
from common.control.envelope import Envelope
from common.control.envelope_governor import GovernorConfig
from common.control.ground_loop import ControlConfig
from common.control.quaternion_feedback import QuaternionGains
from common.control.workspace import Workspace
from common.link.config import LinkConfig
from common.models.params import QuadParams

SIDES: Final = ("common", "master", "slave")


@dataclass(frozen=True)
class SectionSpec:
    """The readers of one section and the side that runs them.

    ``side`` "doc": the section documents a thesis scenario and no code reads it; its
    keys are free. No ``readers`` and no ``lazy``: another process reads it (its name
    is known here, its keys are not checked). ``lazy``: a function importing the
    readers when the section is checked (the master's ``[impair]``, read by the lab,
    which the runtime imports only inside a function)."""

    side: str
    readers: tuple[type, ...] = ()
    lazy: Callable[[], tuple[type, ...]] | None = None

    def reader_classes(self) -> tuple[type, ...]:
        return self.readers + (self.lazy() if self.lazy is not None else ())

    @property
    def checked(self) -> bool:
        """True when this registry checks the section's keys."""
        return self.side != "doc" and (bool(self.readers) or self.lazy is not None)


Registry = Mapping[str, SectionSpec]
"""Section name (dotted for sub-tables) → its spec. A table holding only sub-tables
(``[controller]``) is the prefix of its sections' names."""

COMMON_SECTIONS: Final[Registry] = {
    "vehicle": SectionSpec("common", (QuadParams,)),
    "workspace": SectionSpec("common", (Workspace,)),
    "envelope": SectionSpec("common", (Envelope, GovernorConfig)),
    "controller.slave": SectionSpec("common", (QuaternionGains,)),
    "controller.quaternion": SectionSpec("common", (QuaternionGains,)),
    "controller.nested_saturation": SectionSpec("doc"),
    "scenario": SectionSpec("doc"),
    "link": SectionSpec("common", (LinkConfig,)),
    "control": SectionSpec("common", (ControlConfig,)),
}
"""The sections both processes read (and the scenario documents), with their readers."""

SITE_SECTIONS: Final[Mapping[str, str]] = {
    "slave": "slave",
    "betaflight": "slave",
    "world": "slave",
    "sensor": "slave",
    "avoidance": "slave",
    "impair": "master",
    "ui": "master",
    "fleet": "master",
    "master": "master",
    "virtual": "master",
    "pilot": "master",
    "joystick": "master",
    "bilateral": "master",
    "recorder": "master",
    "map": "master",
    "master_avoidance": "master",
}
"""The sections one site alone reads: name → the site (its readers are the site's)."""


COMMON_REGISTRY: Final[Registry] = {**COMMON_SECTIONS,
                                     **{n: SectionSpec(s) for n, s in SITE_SECTIONS.items()}}
"""The registry of ``common`` alone: the common sections checked, the sites' by name."""


def site_registry(side: str, own: Mapping[str, SectionSpec]) -> dict[str, SectionSpec]:
    """The registry of ``side``: the common sections, its own sections ``own`` (exactly
    those :data:`SITE_SECTIONS` gives it, each with its readers) and the other site's
    section names (keys unchecked), in the order of :data:`SITE_SECTIONS`."""
    mine = [n for n, s in SITE_SECTIONS.items() if s == side]
    if set(own) != set(mine) or any(spec.side != side for spec in own.values()):
        raise ValueError(f"the {side} registers {sorted(own)}; its sections are {mine}")
    out = dict(COMMON_SECTIONS)
    for name, site in SITE_SECTIONS.items():
        out[name] = own[name] if site == side else SectionSpec(site)
    return out


def combine(*registries: Registry) -> dict[str, SectionSpec]:
    """One registry checking every key: for each section, the spec that has readers."""
    out: dict[str, SectionSpec] = {}
    for reg in registries:
        for name, spec in reg.items():
            if name not in out or (spec.checked and not out[name].checked):
                out[name] = spec
    return out


def section_keys(name: str, sections: Registry) -> tuple[str, ...]:
    """Every key a reader of section ``name`` reads (in the readers' order)."""
    keys: list[str] = []
    for cls in sections[name].reader_classes():
        keys += [k for k in config_keys(cls) if k not in keys]
    return tuple(keys)


def _parents(sections: Registry) -> set[str]:
    return {n.rpartition(".")[0] for n in sections if "." in n}


def _suggest(word: str, options: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)


def unknown_section(cf: ConfigFile, dotted: str, sections: Registry) -> ConfigError:
    parent, _, leaf = dotted.rpartition(".")
    names = [n for n in (*sections, *_parents(sections)) if n.rpartition(".")[0] == parent]
    best = _suggest(leaf, [n.rpartition(".")[2] for n in names])
    hint = (f"; did you mean [{parent + '.' if parent else ''}{best[0]}]?" if best else
            f"; known sections: {', '.join(sorted(f'[{n}]' for n in names))}")
    return ConfigError(f"unknown config section [{dotted}] ({cf.origin(dotted)}){hint}")


def unknown_key(cf: ConfigFile, section: str, key: str,
                valid: Iterable[str]) -> ConfigError:
    dotted = f"{section}.{key}"
    valid = list(valid)
    best = _suggest(key, valid)
    hint = (f"; did you mean {section}.{best[0]}?" if best else
            f"; [{section}] has {', '.join(valid)}")
    return ConfigError(f"unknown config key {dotted} ({cf.origin(dotted)}){hint}")


def check_keys(cf: ConfigFile, sections: Registry) -> None:
    """Raise :class:`ConfigError` for the first unknown section of ``cf``, or unknown key
    of a section whose keys ``sections`` checks."""
    parents = _parents(sections)
    for top, value in cf.data.items():
        if top in parents and isinstance(value, dict):
            items = [(f"{top}.{k}", v) for k, v in value.items()]
        else:
            items = [(top, value)]
        for name, table in items:
            spec = sections.get(name)
            if spec is None:
                raise unknown_section(cf, name, sections)
            if not isinstance(table, dict):
                raise ConfigError(f"config key {name} must be a table ({cf.origin(name)})")
            if not spec.checked:
                continue
            valid = section_keys(name, sections)
            for key in table:
                if key not in valid:
                    raise unknown_key(cf, name, key, valid)
