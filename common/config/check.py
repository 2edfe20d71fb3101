"""Check configuration files: ``python -m common.config.check FILE [FILE ...]``.

Every section of each file is validated by the code that will read it (the registry
of :mod:`common.config.sections`: ``[vehicle]`` always; ``[workspace]``,
``[envelope]``, ``[controller.*]``, ``[link]``, ``[control]``, ``[slave]``,
``[impair]``, ``[master]``, ``[ui]``, ``[fleet]``, ``[virtual]``, ``[pilot]``,
``[joystick]``, ``[bilateral]`` and ``[recorder]`` when present), and any section or
key that no reader knows is an error with the nearest valid one. A good file prints
``ok: FILE``; the first problem of a bad file is printed as the one-line
:class:`~common.config.ConfigError` message on stderr, e.g.::

    config key vehicle.mass_kg must be > 0, got -1 (configs/bad.toml)
    unknown config key link.slave_prot (configs/bad.toml); did you mean link.slave_port?

Exit status: 0 when every file is good, 2 when any is not.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence

from common.config.loader import ConfigError, ConfigFile
from common.config.schema import read_config
from common.config.sections import SECTIONS, SIDES, check_keys, reader

EXIT_BAD_CONFIG = 2


def check_config(cf: ConfigFile, sides: Iterable[str] = SIDES) -> None:
    """Validate every section of ``cf`` (keys and values) whose readers run on one of
    ``sides`` (``python -m master`` checks "common" and "master", before any socket);
    raises :class:`ConfigError`."""
    from common.models.params import QuadParams

    sides = set(sides)
    check_keys(cf, sides)
    params = QuadParams.from_section(cf.section("vehicle"))
    for name, spec in SECTIONS.items():
        if spec.side not in sides or name == "vehicle" or not cf.has(name):
            continue
        sec = cf.section(name)
        for cls in map(reader, spec.readers):
            if name == "envelope" and cls.__name__ == "Envelope":
                cls.from_section(params, sec)
            elif hasattr(cls, "from_section"):
                cls.from_section(sec)
            else:
                read_config(cls, sec)


def check_file(path: str) -> None:
    """Validate one file; raises :class:`ConfigError` on the first problem."""
    check_config(ConfigFile.load(path))


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: python -m common.config.check FILE [FILE ...]", file=sys.stderr)
        return EXIT_BAD_CONFIG if not args else 0
    status = 0
    for path in args:
        try:
            check_file(path)
        except ConfigError as exc:
            print(str(exc), file=sys.stderr)
            status = EXIT_BAD_CONFIG
        else:
            print(f"ok: {path}")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
