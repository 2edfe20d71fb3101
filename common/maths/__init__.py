"""Pure maths: quaternion algebra (2.36)–(2.53) and the frames of (3.10)–(3.12)."""
