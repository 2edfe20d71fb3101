"""Examples run from the repository root: ``python examples/minimal_client.py`` (a client
from PROTOCOL.md alone) and ``python -m examples.page_demo`` (the operator page on a
scripted drone). Nothing in the runtime imports them."""
