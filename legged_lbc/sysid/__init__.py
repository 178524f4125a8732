"""System identification: logging joint data from a drive (or a proxy of one) for fitting an actuator net."""
