"""Time-accurate flow (BDF2 dual time) and aeroelastic time marching (Newmark-β): the verification reference."""
