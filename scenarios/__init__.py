"""fleet.scenarios: the shipped scenario files (``*.yaml``) and the files they name (``assets/``).

Installed from the repository folder ``scenarios/`` as package data of ``fleet.scenarios``, so a
wheel carries them too. Find them by name with :func:`fleet.envs.scenario.shipped_scenarios`
and :func:`fleet.envs.scenario.scenario_path` (``fleet train single_uav``,
``fleet.envs.make("single_uav")``); no code lives here.
"""
