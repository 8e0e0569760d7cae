from pathlib import Path

from django.core.management.base import BaseCommand, CommandError

from estimation import InputError
from sessions.bundles import import_path
from sessions.dispatch import enqueue
from sessions.models import Session


class Command(BaseCommand):
    help = "Store a trial bundle (folder or zip) in a session and queue its estimation."

    def add_arguments(self, parser):
        parser.add_argument("session_id", type=int)
        parser.add_argument("path", type=Path)
        parser.add_argument("--no-queue", action="store_true", help="store only; queue later")

    def handle(self, session_id, path, no_queue, **options):
        session = Session.objects.select_related("patient__clinic").filter(pk=session_id).first()
        if session is None:
            raise CommandError(f"there is no session {session_id}")
        machine = session.patient.clinic.machine_for()
        try:
            trial = import_path(session, path, machine=machine)
        except InputError as exc:
            raise CommandError(f"{path}: {exc}") from exc
        if not no_queue:
            enqueue(trial)
        self.stdout.write(f"trial {trial.pk} stored{'' if no_queue else ' and queued'}")
