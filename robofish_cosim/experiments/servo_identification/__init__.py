"""A servo's Servo.fmu parameters from a bench log (`robofish identify servo`), and the simulated
bench that writes such a log."""
