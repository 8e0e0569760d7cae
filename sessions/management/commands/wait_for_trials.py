import time

from django.core.management.base import BaseCommand, CommandError

from sessions.models import Trial


class Command(BaseCommand):
    help = "Wait until no trial is queued or running; print the tally (used by make demo)."

    def add_arguments(self, parser):
        parser.add_argument("--timeout", type=float, default=600.0)

    def handle(self, timeout, **options):
        deadline = time.monotonic() + timeout
        while True:
            pending = Trial.objects.filter(status__in=[Trial.QUEUED, Trial.RUNNING]).count()
            if pending == 0:
                break
            if time.monotonic() > deadline:
                raise CommandError(f"{pending} trials still pending after {timeout:.0f} s")
            self.stdout.write(f"\r{pending} trials to go ", ending="")
            self.stdout.flush()
            time.sleep(1)
        done = Trial.objects.filter(status=Trial.DONE).count()
        failed = Trial.objects.filter(status=Trial.FAILED).count()
        self.stdout.write(f"\n{done} trials done, {failed} failed")
