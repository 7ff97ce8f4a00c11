"""Calls every operation of hssv's OpenAPI document with a client generated from it.

Usage: call_every_route.py DOCUMENT CLIENT_DIR CONTEXT

DOCUMENT is /api/v1/openapi.json as the server answered it, CLIENT_DIR the folder holding the
package openapi-python-client generated from it (`hssv_client`), CONTEXT a JSON file from
tests/it/openapi_client.rs: the server's URL, an operator token, the ids of two finished runs
of one campaign, their scenario's name and the repository root (for a vehicle, a controller
and design weights).

The operations to call are the document's; each has one call below, made with the generated
function of its tag and operation id, which must answer with the status the call expects (one
the document lists for it) and a body parsed as the document says: the named component for
JSON, bytes for application/octet-stream, text for text/*, nothing where there is no content.
An operation of the document without a call here, or a call of no operation, is a failure.
"""

import hashlib
import importlib
import inspect
import json
import re
import sys
import time
import tomllib
from pathlib import Path

SHORT = "settle(0.5); pitch_to(deg(2.0)); hold(1.0);"
WS_KEY = "dGhlIHNhbXBsZSBub25jZQ=="


def main():
    doc_path, client_dir, context_path = sys.argv[1:4]
    doc = json.loads(Path(doc_path).read_text())
    ctx = json.loads(Path(context_path).read_text())
    sys.path.insert(0, client_dir)
    client_pkg = importlib.import_module("hssv_client")
    models = importlib.import_module("hssv_client.models")
    types = importlib.import_module("hssv_client.types")
    root = Path(ctx["root"])

    operations = {}
    for path, item in doc["paths"].items():
        for method, op in item.items():
            operations[op["operationId"]] = (method, path, op)

    operator = client_pkg.AuthenticatedClient(base_url=ctx["url"], token=ctx["token"], timeout=120.0)
    called = {}
    failures = []

    def function(op_id):
        op = operations[op_id][2]
        tag = re.sub(r"[^a-z0-9]+", "_", op["tags"][0].lower())
        return importlib.import_module(f"hssv_client.api.{tag}.{op_id}")

    def call(op_id, expected, client=None, **kwargs):
        """Calls one operation; checks and returns its parsed body (None after a failure)."""
        if op_id not in operations:
            failures.append(f"{op_id}: called here but not in the document")
            return None
        method, path, op = operations[op_id]
        at = f"{op_id} ({method.upper()} {path})"
        called[op_id] = None
        try:
            module = function(op_id)
        except ImportError as e:
            failures.append(f"{at}: the generated client has no function for it ({e})")
            return None
        if isinstance(kwargs.get("body"), types.File):
            # Bytes go as the generated File, not as whatever an untyped schema made of them.
            annotation = inspect.signature(module.sync_detailed).parameters["body"].annotation
            if "File" not in str(annotation):
                failures.append(f"{at}: the generated client takes its body as {annotation}, not as File")
                return None
        response = module.sync_detailed(client=client or operator, **kwargs)
        called[op_id] = response.status_code
        documented = op["responses"].get(str(expected))
        if documented is None:
            failures.append(f"{at}: the call expects {expected}, which the document does not list")
            return None
        if response.status_code != expected:
            failures.append(f"{at}: {response.status_code}, expected {expected}: {response.content[:500]!r}")
            return None
        problem = parsed_type_problem(doc, documented, response.parsed, types)
        if problem:
            failures.append(f"{at}: {expected}: {problem}")
            return None
        print(f"ok {method.upper()} {path} {expected} {type(response.parsed).__name__}")
        return response.parsed

    def model(name, value):
        return getattr(models, name).from_dict(value)

    # The server's own view of itself.
    call("health_get", 200)
    call("meta_get", 200)
    call("tokens_me", 200)
    call("metrics_get", 200)

    # Tokens: an engineer's to revoke at the end, an agent's for the agent protocol.
    call("tokens_create", 201, body=model("NewToken", {"role": "engineer", "name": "client-engineer"}))
    agent_token = function("tokens_create").sync(
        client=operator, body=model("NewToken", {"role": "agent", "name": "client-agent"})
    )
    if not isinstance(agent_token, models.TokenCreated):
        sys.exit(f"FAILED: the agent's token was not created: {agent_token}")
    agent = client_pkg.AuthenticatedClient(base_url=ctx["url"], token=agent_token.token, timeout=120.0)
    call("tokens_list", 200)

    # Scenarios.
    call("scenarios_validate", 200, body=model("ScriptRequest", {"source": SHORT}))
    stored = call(
        "scenarios_create", 201, body=model("NewScenario", {"name": "client-scenario", "source": SHORT})
    )
    call("scenarios_list", 200, limit=10)
    if stored is not None:
        call("scenarios_get", 200, id=stored.id)

    # Vehicles and controllers.
    call("vehicles_list", 200)
    vehicle_toml = (root / "tests/fixtures/fast-pitched.toml").read_text()
    call("vehicles_upload", 201, body=model("VehicleUpload", {"source": vehicle_toml}))
    call("vehicles_get", 200, name="fast-pitched")
    controller = json.loads((root / "runner/model/presets/controllers/reference.json").read_text())
    controller["name"] = "client-controller"
    call("controllers_upload", 201, body=model("ControllerFile", controller))
    call("controllers_list", 200)
    call("controllers_get", 200, id="client-controller")
    call("controllers_analysis", 200, id="client-controller", points=50)
    call("controller_state_get", 200, id="client-controller")
    call("controller_versions_list", 200)
    # Approval needs a passing verification suite first: refused, as documented.
    call("controller_approve", 409, id="client-controller")
    call("controller_retire", 200, id="client-controller")
    weights = tomllib.loads((root / "scenarios/design/reference-weights.toml").read_text())
    weights["name"] = "client-hinf"
    call(
        "controllers_design",
        201,
        body=model("DesignRequest", {"vehicle": "tunnel-scale-2015", "weights": weights}),
    )

    # The finished runs of one campaign, their files and statistics.
    done, campaign = ctx["runs"], ctx["campaign"]
    call("runs_list", 200, limit=10)
    call("runs_get", 200, id=done[0])
    call("runs_series", 200, id=done[0], rate_hz=20.0)
    csv = call("runs_csv", 200, id=done[0])
    if csv is not None and not csv.startswith("t_s"):
        failures.append(f"runs_csv: not the CSV of a run: {csv[:200]!r}")
    mcap = call("runs_mcap", 200, id=done[0])
    recording = mcap.payload.read() if mcap is not None else b""
    if mcap is not None and not recording.startswith(b"\x89MCAP0\r\n"):
        failures.append(f"runs_mcap: not an MCAP file: {recording[:16]!r}")
    call("campaigns_list", 200)
    call("campaigns_get", 200, id=campaign)
    call("campaigns_stats", 200, id=campaign)
    call("trends_get", 200, scenario=ctx["scenario"])
    # Two steady short runs hold too little of the motion to fit a vehicle: refused, as documented.
    call("vehicles_identify", 422, body=model("IdentifyRequest", {"runs": done}))

    # A test session with a note and its report.
    session = call(
        "sessions_open",
        201,
        body=model(
            "NewSession", {"tunnel": "tunnel A", "vehicle": "tunnel-scale-2015", "purpose": "client test"}
        ),
    )
    if session is not None:
        call("sessions_list", 200)
        call("sessions_get", 200, id=session.id)
        call("sessions_note", 201, id=session.id, body=model("NewNote", {"text": "water at 18 °C"}))
        call("sessions_notes", 200, id=session.id)
        call("sessions_report", 200, id=session.id)
        html = call("sessions_report_html", 200, id=session.id)
        if html is not None and "<html" not in html.lower():
            failures.append(f"sessions_report_html: not an HTML page: {html[:200]!r}")
        call("sessions_close", 200, id=session.id)

    # A suite judged elsewhere, stored; the test clock.
    suite = call(
        "suites_create",
        201,
        body=model("JudgedSuite", {"trigger": "cli", "name": "client-suite", "status": "passed"}),
    )
    call("suites_list", 200)
    if suite is not None:
        call("suites_get", 200, id=suite.id)
    call("test_clock_get", 200)
    call("test_clock_set", 200, body=model("AdvanceClock", {"advance_s": 1.0}))

    # The agent protocol, by hand: a queued run claimed, relayed, its recording uploaded, reported.
    registered = call(
        "agents_register",
        201,
        client=agent,
        body=model("RegisterRequest", {"name": "client-agent", "sim_slots": 1}),
    )
    submitted = call(
        "runs_submit", 201, body=model("InlineRunRequest", {"name": "client-agent-run", "source": SHORT})
    )
    if registered is not None and submitted is not None:
        aid, run = registered.agent_id, submitted.runs[0].id
        claimed = call(
            "agents_claim",
            200,
            client=agent,
            id=aid,
            body=model("ClaimRequest", {"sim": 1, "wait_ms": 10000}),
        )
        if claimed is not None and [r.id for r in claimed.runs] != [run]:
            failures.append(f"agents_claim: claimed {[r.id for r in claimed.runs]}, not run {run}")
        call("agents_heartbeat", 200, client=agent, id=aid)
        call("agents_control", 200, client=agent, id=aid, wait_ms=0)
        frame = json.dumps({"run": run, "type": "telemetry", "t": 0.1}) + "\n"
        call("agents_telemetry", 204, client=agent, id=aid, run=run, body=types.File(payload=frame.encode()))
        call("agents_upload_state", 200, client=agent, id=aid, run=run)
        sha = hashlib.sha256(recording).hexdigest()
        call(
            "agents_upload_chunk",
            200,
            client=agent,
            id=aid,
            run=run,
            file="client.mcap",
            offset=0,
            x_hssv_sha256=sha,
            body=types.File(payload=recording),
        )
        report = {
            "id": run,
            "status": "done",
            "verdict": "pass",
            "metrics": [],
            "checks": [],
            "events": [],
            "recording": {"file": "client.mcap", "bytes": len(recording), "sha256": sha},
            "finished_at": int(time.time() * 1000),
        }
        reported = call(
            "agents_report", 200, client=agent, id=aid, body=model("ReportRequest", {"reports": [report]})
        )
        if reported is not None and reported.accepted != [run]:
            failures.append(
                f"agents_report: accepted {reported.accepted}, not run {run}: {reported.to_dict()}"
            )
    call("agents_list", 200)
    call("queue_get", 200)
    # A queued run (no agent claims it any more) cancelled.
    queued = function("runs_submit").sync(
        client=operator, body=model("InlineRunRequest", {"name": "client-cancelled", "source": SHORT})
    )
    if queued is not None:
        call("runs_cancel", 200, id=queued.runs[0].id, body=model("CancelRequest", {"reason": "client test"}))

    # The live views are WebSocket upgrades: the switch is the answer.
    call(
        "live_upgrade",
        101,
        upgrade="websocket",
        connection="Upgrade",
        sec_web_socket_version="13",
        sec_web_socket_key=WS_KEY,
    )
    upgrade = {
        "Upgrade": "websocket",
        "Connection": "Upgrade",
        "Sec-WebSocket-Version": "13",
        "Sec-WebSocket-Key": WS_KEY,
        "Sec-WebSocket-Protocol": "foxglove.websocket.v1",
    }
    call("foxglove_upgrade", 101, client=operator.with_headers(upgrade))

    call("tokens_revoke", 200, name="client-engineer")

    for op_id in sorted(set(operations) - set(called)):
        method, path, _ = operations[op_id]
        failures.append(f"{op_id} ({method.upper()} {path}): in the document, but no call here")
    print(f"{len(called)} of {len(operations)} operations called")
    if failures:
        print("FAILED:\n" + "\n".join(failures))
        sys.exit(1)


def component(ref):
    return ref.rsplit("/", 1)[-1]


def class_names(doc, schema):
    """The generated classes a JSON body of this schema may parse into (a `$ref`, or each
    named branch of its `oneOf`/`anyOf`), as lower-case names without separators."""
    names = set()
    if "$ref" in schema:
        name = component(schema["$ref"])
        names.add(re.sub(r"[^a-z0-9]", "", name.lower()))
        schema = doc["components"]["schemas"][name]
    for branch in schema.get("oneOf", []) + schema.get("anyOf", []):
        names |= class_names(doc, branch)
    return names


def parsed_type_problem(doc, documented, parsed, types):
    """Why `parsed` is not what the documented response says (None when it is)."""
    content = documented.get("content") or {}
    if not content:
        return None if parsed is None else f"no content documented, yet parsed {parsed!r}"
    ((media_type, media),) = content.items()
    if media_type == "application/json":
        expected = class_names(doc, media["schema"])
        got = re.sub(r"[^a-z0-9]", "", type(parsed).__name__.lower())
        if got not in expected:
            return f"parsed as {type(parsed).__name__}, not one of {sorted(expected)}"
        return None
    if media_type == "application/octet-stream":
        if not isinstance(parsed, types.File):
            return f"bytes documented, parsed as {type(parsed).__name__}"
        return None
    if media_type.startswith("text/"):
        if not isinstance(parsed, str) or not parsed:
            return f"text documented, parsed as {type(parsed).__name__} {parsed!r:.100}"
        return None
    return f"a response of {media_type}, which the call cannot check"


if __name__ == "__main__":
    main()
