import datetime
import statistics
import time

from django.contrib.auth import get_user_model
from django.core.cache import cache
from django.core.management.base import BaseCommand
from django.db import connection, transaction
from django.test import Client
from django.test.utils import CaptureQueriesContext

from patients.models import Clinic, Membership, Patient
from sessions.models import EstimationRun, Session, Trial


class Command(BaseCommand):
    help = (
        "Benchmark: a clinic of N patients x 12 weeks x 4 trials; median server time of the patient page, the "
        "progress endpoint and the cohort summary. Run it on the database you deploy (PostgreSQL)."
    )

    def add_arguments(self, parser):
        parser.add_argument("--patients", type=int, default=1000)
        parser.add_argument("--repeat", type=int, default=15)

    def handle(self, patients, repeat, **options):
        clinic, user = bench_clinic(patients)
        client = Client(HTTP_HOST="127.0.0.1")  # an allowed host, as a browser would send
        client.force_login(user)
        target = Patient.objects.filter(clinic=clinic).order_by("pk")[patients // 2]
        cache.clear()  # the first cohort-summary request computes it
        for name, path in (
            ("patient list", "/"),
            ("patient page", f"/patients/{target.pk}/"),
            ("progress endpoint", f"/api/v1/patients/{target.pk}/progress/"),
            ("cohort summary", "/api/v1/cohort/summary/"),
        ):
            times = []
            for _ in range(repeat):
                with CaptureQueriesContext(connection) as queries:
                    start = time.perf_counter()
                    response = client.get(path)
                    times.append(1000 * (time.perf_counter() - start))
                assert response.status_code == 200, (path, response.status_code)
            self.stdout.write(
                f"{name:18s} median {statistics.median(times):7.1f} ms (first request {times[0]:.1f} ms, "
                f"min {min(times):.1f}), {len(queries)} queries; target 200 ms"
            )
        trials = Trial.objects.filter(session__patient__clinic=clinic).count()
        self.stdout.write(f"{connection.vendor}, {patients} patients, {trials} trials")


@transaction.atomic
def bench_clinic(patients: int):
    """The bench clinic of ``patients`` x 12 weeks x 4 trials with run summaries, built once, and its user."""
    clinic, created = Clinic.objects.get_or_create(name=f"Bench clinic {patients}")
    user, _ = get_user_model().objects.get_or_create(username=f"bench-{patients}")
    Membership.objects.get_or_create(user=user, clinic=clinic)
    if not created:
        return clinic, user
    Patient.objects.bulk_create(
        Patient(clinic=clinic, code=f"B{k:04d}", group="aclr", involved_leg="left" if k % 2 else "right")
        for k in range(patients)
    )
    people = list(Patient.objects.filter(clinic=clinic))
    Session.objects.bulk_create(
        Session(patient=p, week=w, date=datetime.date(2026, 1, 5) + datetime.timedelta(weeks=w - 1))
        for p in people
        for w in range(1, 13)
    )
    sessions = list(Session.objects.filter(patient__clinic=clinic))
    now = datetime.datetime.now(datetime.UTC)
    Trial.objects.bulk_create(
        Trial(session=s, leg=leg, load_fraction_bw=load, status=Trial.DONE, processed_at=now)
        for s in sessions
        for leg in ("left", "right")
        for load in (0.3, 0.5)
    )
    trials = list(Trial.objects.filter(session__patient__clinic=clinic).only("pk", "leg"))
    runs = EstimationRun.objects.bulk_create(
        EstimationRun(
            trial=t,
            pipeline_version="bench",
            status="done",
            reps_estimated=12 + (t.pk % 3),
            reps_measured=12 + (t.pk % 2),
            peak_force_estimated_n=1500.0 + t.pk % 97,
            peak_force_measured_n=1510.0 + t.pk % 89,
            displacement_nrmse=0.04,
            force_nrmse=0.07,
            reps_error=0.0,
        )
        for t in trials
    )
    for trial, run in zip(trials, runs, strict=True):
        trial.current_run = run
    Trial.objects.bulk_update(trials, ["current_run"], batch_size=2000)
    if connection.vendor == "postgresql":
        # Fresh statistics, as autovacuum keeps them on a clinic's database: without them the planner
        # takes 48,000 new rows for 40 and scans the trials for every patient page.
        with connection.cursor() as cursor:
            cursor.execute("ANALYZE")
    return clinic, user
