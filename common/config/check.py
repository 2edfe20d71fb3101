"""Check configuration files: ``python -m common.config.check FILE [FILE ...]``.

Each file is parsed and every section the project knows is validated by the code that
will read it (``[vehicle]`` always; ``[workspace]``, ``[controller.*]`` and ``[link]``
when present). A good file prints ``ok: FILE``; the first problem of a bad file is
printed as the one-line :class:`~common.config.ConfigError` message on stderr, e.g.::

    config key vehicle.mass_kg must be > 0, got -1 (configs/bad.toml)

Exit status: 0 when every file is good, 2 when any is not.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from common.config.loader import ConfigError, ConfigFile

EXIT_BAD_CONFIG = 2


def check_file(path: str) -> None:
    """Validate one file; raises :class:`ConfigError` on the first problem."""
    from common.models.params import QuadParams

    cf = ConfigFile.load(path)
    QuadParams.from_section(cf.section("vehicle"))
    if cf.has("workspace"):
        from common.control.workspace import Workspace

        Workspace.from_section(cf.section("workspace"))
    if cf.has("controller"):
        from common.control.quaternion_feedback import QuaternionGains

        controllers = cf.section("controller")
        for name in controllers.data:
            sub = controllers.sub(name)
            if "K_pt" in sub.data or "K_pa" in sub.data:
                QuaternionGains.from_section(sub)
    if cf.has("link"):
        from common.link.config import LinkConfig

        LinkConfig.from_section(cf.section("link"))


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
