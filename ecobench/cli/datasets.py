"""``ecobench datasets``: the bundled drive cycles and routes."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from ecobench.cli.common import DebugOpt, JsonOpt, QuietOpt, cli_errors, emit
from ecobench.data.cycles import load_cycle, load_route, registry

app = typer.Typer(help="List the bundled datasets (real public drive cycles, routes, bench logs).", no_args_is_help=True)


@app.command("list", help="List bundled cycles and routes with their source and licence.\n\nExample: ecobench datasets list --json")
def list_(
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    with cli_errors(debug):
        reg = registry()
        rows = []
        for name, entry in sorted(reg["cycles"].items()):
            c = load_cycle(name)
            rows.append({
                "name": name, "type": "cycle", "kind": entry["kind"], "duration_s": c.duration_s,
                "distance_km": round(c.distance_m / 1000, 3), "max_speed_kmh": round(float(c.speed_mps.max()) * 3.6, 1),
                "parts": ", ".join(f"{p['name']}={p['road']}" for p in entry["parts"]),
                "description": entry["description"], "source": entry["source"], "licence": entry["licence"],
            })
        for name, entry in sorted(reg["routes"].items()):
            r = load_route(name)
            rows.append({"name": name, "type": "route", "kind": entry["kind"], "distance_km": round(r.length_m / 1000, 2),
                         "description": entry["description"], "source": entry["source"], "licence": entry["licence"]})
        for name, entry in sorted(reg.get("bench", {}).items()):
            rows.append({"name": name, "type": "bench log", "kind": entry["kind"], "description": entry["description"],
                         "source": entry.get("generator", ""), "licence": entry.get("licence", "")})
        result = {"datasets": rows, "stand_ins": reg.get("stand_ins", {})}

        def render(console):
            table = Table(title="Bundled datasets")
            for col in ("name", "type", "kind", "km", "description"):
                table.add_column(col)
            for r in rows:
                table.add_row(r["name"], r["type"], r["kind"], str(r.get("distance_km", "")), r["description"])
            console.print(table)
            for name, s in reg.get("stand_ins", {}).items():
                console.print(f"{name}: not public -> stand-in '{s['stand_in']}' ({s['reason']})")

        emit(result, as_json=json_out, quiet=quiet, render=render)
