"""fleet: teach fleets of inspection drones to fly power plants by reinforcement learning."""

__version__ = "0.1.0"
