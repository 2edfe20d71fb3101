"""The remote environment: a world of obstacles in R, distances and ray casts against it
(:mod:`common.world.geometry`), its file format (:mod:`common.world.world`) and the
emulated range sensor (:mod:`common.world.sensor`). docs/world.md."""
