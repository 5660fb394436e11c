"""Write the README's parameter tables from the declarations (``jackknife_ros.common.config``).

    python docs/gen_parameter_tables.py          # rewrite README.md in place
    python docs/gen_parameter_tables.py --check  # exit 1 if README.md is not up to date

Each table sits between ``<!-- parameters:NAME -->`` and ``<!-- /parameters:NAME -->`` in the
README; everything outside the markers is left alone. ``test/test_config_schema.py`` runs the check.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / 'README.md'

# Declarative table, one row per README table (rows alike by design).
#: Table name -> ([(module, class, key prefix)], whether the rows are a node's ROS parameters,
#: (module, name of the tuple of the only fields shown) or None for all).
TABLES: dict[str, tuple[list[tuple[str, str, str]], bool, tuple[str, str] | None]] = {
    'ekf_observer': ([('jackknife_ros.nodes.ekf_observer', 'EkfObserverParameters', '')], True, None),
    'j1939_bridge': ([('jackknife_ros.nodes.j1939_bridge', 'J1939BridgeParameters', '')], True, None),
    'mcap_recorder': ([('jackknife_ros.nodes.mcap_recorder', 'McapRecorderParameters', '')], True, None),
    'bag_player': ([('jackknife_ros.nodes.bag_player', 'BagPlayerParameters', '')], True, None),
    'truck_plant': ([('sim_nodes.nodes.truck_plant', 'TruckPlantParameters', '')], True, None),
    'brake_controller': ([('sim_nodes.nodes.brake_controller', 'BrakeControllerParameters', '')], True, None),
    'stability_controller': ([('jackknife_ros.nodes.stability_controller', 'StabilityControllerParameters', '')],
                             True, None),
    'stability.yaml': ([('jackknife_ros.mitigation.config', 'StabilityConfig', '')], False, None),
    'observer.yaml': ([('jackknife_ros.observer.config', 'ObserverConfig', '')], False, None),
    'vehicle': ([('jackknife_ros.vehicle.params', 'VehicleParams', '')], False, None),
    'vehicle-derived': ([('jackknife_ros.vehicle.params', 'DerivedVehicle', '')], False, None),
    'plant.yaml': ([('sim_nodes.plant.config', 'PlantConfig', '')], False, None),
    'brakes.yaml': ([('sim_nodes.brakes.config', 'BrakesFile', '')], False, None),
    'scenario-file': ([('sim_nodes.scenarios', 'ScenarioFile', '')], False, None),
    'scenario': ([('sim_nodes.scenarios', 'Scenario', ''), ('sim_nodes.scenarios', 'RoadSpec', 'road.'),
                  ('sim_nodes.scenarios', 'SegmentSpec', 'road.segments[].'),
                  ('sim_nodes.scenarios', 'LaneChangeSpec', 'road.lane_change.'),
                  ('sim_nodes.scenarios', 'BrakingSpec', 'braking.')], False, None),
    'scenario-driver': ([('sim_nodes.world.driver', 'DriverConfig', 'driver.')], False,
                        ('sim_nodes.scenarios', 'DRIVER_KEYS')),
}


def table(name: str) -> str:
    from jackknife_ros.common.config_tables import markdown_table
    parts, node, only = TABLES[name]
    classes = [(getattr(importlib.import_module(m), c), prefix) for m, c, prefix in parts]
    fields = getattr(importlib.import_module(only[0]), only[1]) if only else None
    return markdown_table(classes, read_only_column=node, only=fields)


def render(text: str) -> str:
    """``text`` with every marked table replaced by the current declaration's table."""
    for name in TABLES:
        begin, end = f'<!-- parameters:{name} -->', f'<!-- /parameters:{name} -->'
        pattern = re.compile(re.escape(begin) + r'.*?' + re.escape(end), re.S)
        if not pattern.search(text):
            raise SystemExit(f'{README}: no {begin} … {end} block')
        text = pattern.sub(lambda _m: f'{begin}\n{table(name)}\n{end}', text)
    return text


# The same --check/rewrite main as the other docs generator, deliberately: each script runs
# alone by path (and through runpy in the tests), so they share no module.
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--check', action='store_true', help='only check that README.md is up to date')
    args = ap.parse_args(argv)
    old = README.read_text(encoding='utf-8')
    new = render(old)
    if args.check:
        if new != old:
            print(f'{README} parameter tables are out of date: run python docs/gen_parameter_tables.py',
                  file=sys.stderr)
            return 1
        return 0
    README.write_text(new, encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
