import datetime
import json
from pathlib import Path

from django.core.management.base import BaseCommand, CommandError
from django.db import transaction

from estimation import InputError, read_cohort
from patients.models import Clinic, Machine, Patient
from sessions.bundles import import_path
from sessions.dispatch import enqueue
from sessions.models import Session


class Command(BaseCommand):
    help = "Import a cohort folder (cohort.json, patients, weekly sessions, trial bundles) into a clinic."

    def add_arguments(self, parser):
        parser.add_argument("clinic")
        parser.add_argument("path", type=Path)
        parser.add_argument("--no-queue", action="store_true")
        parser.add_argument(
            "--start-date",
            type=datetime.date.fromisoformat,
            default=datetime.date(2026, 1, 5),
            help="date of week 1 (sessions are a week apart)",
        )

    def handle(self, clinic, path, no_queue, start_date, **options):
        clinic_obj = Clinic.objects.filter(name=clinic).first()
        if clinic_obj is None:
            raise CommandError(f"there is no clinic {clinic!r} (add_clinic_user creates one)")
        try:
            patients, trials = read_cohort(path)
        except InputError as exc:
            raise CommandError(str(exc)) from exc
        if clinic_obj.machine_for() is None:
            # A clinic without machines gets the paper's machine as its default; trial.json blocks override it.
            clinic_obj.adopt_if_first(Machine.objects.get_or_create(clinic=clinic_obj, name="Body Masters MD-122")[0])
        machine = clinic_obj.machine_for()
        stored = failed = 0
        for record in patients:
            patient, _ = Patient.objects.update_or_create(
                clinic=clinic_obj,
                code=record["id"],
                defaults={
                    "group": record["group"],
                    "involved_leg": record.get("involved_leg"),
                    "mass_kg": record.get("mass_kg"),
                    "surgery_date": self._surgery_date(record, start_date),
                },
            )
            for trial in (t for t in trials if t.patient == record["id"]):
                week = self._week(trial.path)
                session, _ = Session.objects.get_or_create(
                    patient=patient,
                    week=week,
                    defaults={
                        "date": start_date + datetime.timedelta(weeks=week - 1),
                        "body_mass_kg": record.get("mass_kg"),
                    },
                )
                try:
                    with transaction.atomic():
                        stored_trial = import_path(session, trial.path, machine=machine)
                except InputError as exc:
                    failed += 1
                    self.stderr.write(f"{trial.path}: {exc}")
                    continue
                stored += 1
                if not no_queue:
                    enqueue(stored_trial)
        self.stdout.write(f"{stored} trials stored for {len(patients)} patients, {failed} refused")

    @staticmethod
    def _surgery_date(record: dict, start_date: datetime.date) -> datetime.date | None:
        """cohort.json's optional ``surgery_weeks_before_week1`` (checked by the cohort schema) as a date."""
        weeks = record.get("surgery_weeks_before_week1")
        return None if weeks is None else start_date - datetime.timedelta(weeks=weeks)

    @staticmethod
    def _week(bundle: Path) -> int:
        doc = json.loads((bundle / "trial.json").read_text()) if bundle.is_dir() else {}
        week = doc.get("week")
        if isinstance(week, int) and week >= 1:
            return week
        digits = "".join(ch for ch in bundle.parent.name if ch.isdigit())
        return int(digits) if digits else 1
