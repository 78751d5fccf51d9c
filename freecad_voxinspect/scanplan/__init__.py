"""Scan planning (thesis Ch. 2 §3): stable orientations, laser passes, multi-cavity table layout, the I++ DME
program and the link that sends it to the machine. Pure functions over plain data; nothing imports FreeCAD.

Typical use (CLI and GUI alike)::

    plan = plan_scan(nominal, cavities=8, progress=cb)          # cb may raise Cancelled
    write_plan_json(plan, "plan.json"); program = dme_program(plan)
    points, coverage = predict_scan(nominal, plan)              # virtual scan along the plan
    with DmeSimulator() as sim: send_program(sim.url, program)  # dry run; real machine: socket://host:1294
"""

from freecad_voxinspect.scanplan.link import LinkError, LinkResult, send_program
from freecad_voxinspect.scanplan.machine import CMM, LineScanner, Table
from freecad_voxinspect.scanplan.plan import ScanPlan, plan_scan, predict_scan
from freecad_voxinspect.scanplan.program import (
    DmeProgram,
    dme_program,
    plan_summary,
    plan_to_dict,
    read_program,
    write_plan_json,
    write_program,
)
from freecad_voxinspect.scanplan.simulator import DmeSimulator

__all__ = ["CMM", "LineScanner", "Table", "ScanPlan", "plan_scan", "predict_scan", "DmeProgram", "dme_program",
           "plan_summary", "plan_to_dict", "read_program", "write_plan_json", "write_program", "LinkError",
           "LinkResult", "send_program", "DmeSimulator"]
