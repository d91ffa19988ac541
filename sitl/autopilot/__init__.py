"""A PX4-like autopilot core (pure, driven by sim time): parameters, modes, commander with
offboard rules and failsafe, attitude and rate controllers, control allocation, land detector."""
