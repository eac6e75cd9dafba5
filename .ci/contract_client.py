"""The generated Python client, used as a user would (.ci/contract step 2).

Run as `python -W error .ci/contract_client.py BASE_URL WRITE_KEY` with the package that
openapi-python-client generated from openapi/openapi.json on PYTHONPATH. It builds a custom
scenario with the client's typed models only (no hand-written JSON), validates it, submits a
job of it and of the tight-gap built-in, waits for the job to end, and reads its runs, a run's
plot and the validation summary of a sweep; then it fits a driver profile from the committed
example log (examples/fit-samples.csv), once as JSON rows and once as a multipart CSV, both
built from the typed models. Any answer that the client cannot parse into its model, any run
that did not succeed, or two fits of one log that disagree, exits non-zero.
"""

import csv
import io
import sys
import time
from pathlib import Path

from tdsteer_client import AuthenticatedClient
from tdsteer_client.api.drivers import create_driver, create_fit
from tdsteer_client.api.jobs import get_job, get_plot, list_runs, submit
from tdsteer_client.models import (
    CreateDriver,
    CreateFitFilesBody,
    DriverResponse,
    FitOneLogRequest,
    FitReport,
    LogSampleDto,
    SteeringTimingRequest,
    BuiltinTightGapSpec,
    BuiltinTightGapSpecBuiltin,
    CustomScenarioSpec,
    CustomScenarioSpecEgo,
    CustomScenarioSpecObstaclesItem,
    CustomScenarioSpecObstaclesItemConstantVelocity,
    CustomScenarioSpecObstaclesItemConstantVelocityType,
    CustomScenarioSpecRoadEdgesItem,
    CustomScenarioSpecRoadEdgesItemSide,
    JobDto,
    RunPage,
    Status,
    SubmitJobRequest,
    SubmitView,
    SweepRequest,
    SweepRequestVary,
    Validated,
)
from tdsteer_client.types import File

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def fail(message):
    print(f"contract_client: {message}", file=sys.stderr)
    sys.exit(1)


def expect(value, kind, what):
    if not isinstance(value, kind):
        fail(f"{what}: expected {kind.__name__}, got {value!r}")
    return value


def custom_scene():
    """A parked car 40 m ahead, 0.5 m left of the ego's line, between two straight edges."""
    parked = CustomScenarioSpecObstaclesItem(
        id="parked",
        length=4.5,
        width=1.8,
        trajectory=CustomScenarioSpecObstaclesItemConstantVelocity(
            type_=CustomScenarioSpecObstaclesItemConstantVelocityType.CONSTANT_VELOCITY,
            position=[40.0, 0.5],
            velocity=[0.0, 0.0],
            yaw=0.0,
        ),
    )
    left = CustomScenarioSpecRoadEdgesItem(
        points=[[-10.0, 4.0], [200.0, 4.0]],
        side=CustomScenarioSpecRoadEdgesItemSide.LEFT,
        id="left",
    )
    right = CustomScenarioSpecRoadEdgesItem(
        points=[[-10.0, -4.0], [200.0, -4.0]],
        side=CustomScenarioSpecRoadEdgesItemSide.RIGHT,
        id="right",
    )
    return CustomScenarioSpec(
        ego=CustomScenarioSpecEgo(speed_kmh=50.0, position=[0.0, 0.0], yaw=0.0),
        obstacles=[parked],
        road_edges=[left, right],
        duration=4.0,
    )


def main():
    base, key = sys.argv[1], sys.argv[2]
    with AuthenticatedClient(base_url=base, token=key, raise_on_unexpected_status=True) as client:
        run(client)


def run(client):
    scene = custom_scene()
    gap = BuiltinTightGapSpec(builtin=BuiltinTightGapSpecBuiltin.TIGHT_GAP, speed_kmh=60.0)

    # A sweep validated, summary view: counts only.
    vary = SweepRequestVary.from_dict({"speed_kmh": [40.0, 50.0, 60.0]})
    sweep = SubmitJobRequest(sweep=SweepRequest(base=gap, vary=vary))
    checked = submit.sync(client=client, body=sweep, validate_only=True, view=SubmitView.SUMMARY)
    expect(checked, Validated, "validate_only of a sweep")
    if checked.runs != 3:
        fail(f"the sweep of three speeds validated as {checked.runs} runs")

    # The job: the custom scene and the built-in.
    job = submit.sync(client=client, body=SubmitJobRequest(scenarios=[scene, gap]))
    job = expect(job, JobDto, "submitting the job")
    if job.progress.total != 2:
        fail(f"a job of two scenarios has {job.progress.total} runs")
    deadline = time.monotonic() + 120.0
    while job.status in (Status.QUEUED, Status.RUNNING):
        if time.monotonic() > deadline:
            fail(f"job {job.id} still {job.status} after 120 s")
        time.sleep(0.2)
        job = expect(get_job.sync(job.id, client=client), JobDto, "reading the job")
    if job.status != Status.SUCCEEDED:
        fail(f"job {job.id} ended {job.status}: {job.error}")

    runs = expect(list_runs.sync(job.id, client=client), RunPage, "listing the runs")
    if [run.index for run in runs.items] != [0, 1]:
        fail(f"runs listed as {[run.index for run in runs.items]}")
    for run in runs.items:
        if run.status != Status.SUCCEEDED:
            fail(f"run {run.index} ended {run.status}: {run.error}")
    plot = get_plot.sync(job.id, 0, "trajectory.svg", client=client)
    svg = plot.encode() if isinstance(plot, str) else plot
    if not isinstance(svg, bytes) or b"<svg" not in svg:
        fail(f"run 0's trajectory plot: {str(plot)[:200]!r}")
    print(f"contract_client: job {job.id} ran {len(runs.items)} runs through the generated client")
    fit(client)


def fit(client):
    """The example log fitted as JSON rows and as a multipart CSV: the same parameters."""
    profile = create_driver.sync(client=client, body=CreateDriver(name="contract client"))
    profile = expect(profile, DriverResponse, "creating a driver profile")
    # examples/fit-environment.json: the tight gap of 0.6 m over 50 m at 60 km/h.
    environment = BuiltinTightGapSpec(
        builtin=BuiltinTightGapSpecBuiltin.TIGHT_GAP, gap=0.6, dx=50.0, speed_kmh=60.0
    )
    text = (EXAMPLES / "fit-samples.csv").read_text()
    rows = [LogSampleDto(**{k: float(v) for k, v in row.items()}) for row in csv.DictReader(io.StringIO(text))]
    as_json = create_fit.sync(
        profile.id,
        client=client,
        body=FitOneLogRequest(environment=environment, samples=rows, steering_timing=SteeringTimingRequest.AUTO),
    )
    as_json = expect(as_json, FitReport, "a fit of JSON rows")
    form = CreateFitFilesBody(
        environment=environment,
        samples=File(payload=io.BytesIO(text.encode()), file_name="log.csv", mime_type="text/csv"),
    )
    as_csv = expect(create_fit.sync(profile.id, client=client, body=form), FitReport, "a fit of a CSV")
    a, b = as_json.parameters.sensitivity_gain, as_csv.parameters.sensitivity_gain
    if not (a > 0 and abs(a - b) <= 1e-9 * abs(a)):
        fail(f"the example log fitted K_sen {a} as JSON and {b} as CSV")
    print(f"contract_client: the example log fitted K_sen {a:.4f} as JSON rows and as CSV ({as_json.status.value})")


if __name__ == "__main__":
    main()
