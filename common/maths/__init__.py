"""Pure maths: quaternion algebra (2.36)–(2.53), the frames of (3.10)–(3.12) and the delay
line u(t − h) of (4.14), (4.28) that the predictors and the simulator both stand on."""
