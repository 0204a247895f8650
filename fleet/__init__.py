"""fleet: teach fleets of inspection drones to fly power plants by reinforcement learning."""

__version__ = "0.1.0"


def __getattr__(name: str):
    """``fleet.load_policy`` (:mod:`fleet.field.deploy`), imported on first use: torch loads then,
    not with every ``fleet`` command."""
    if name == "load_policy":
        from fleet.field.deploy import load_policy

        return load_policy
    raise AttributeError(f"module 'fleet' has no attribute {name!r}")
