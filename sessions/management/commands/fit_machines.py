from django.contrib.auth import get_user_model
from django.core.management.base import BaseCommand, CommandError

from patients.models import Machine, MachineFit
from sessions.dispatch import enqueue_fit, reprocess_machine


class Command(BaseCommand):
    help = (
        "Fit each of a clinic's machines from its instrumented trials, in this process, and queue the "
        "machine's trials again where the fit is adopted (make demo: the calibrated peak and its interval)."
    )

    def add_arguments(self, parser):
        parser.add_argument("clinic")
        parser.add_argument("username", help="the clinic admin the fit and the re-processing are audited as")

    def handle(self, clinic, username, **options):
        user = get_user_model().objects.filter(username=username).first()
        if user is None:
            raise CommandError(f"no user {username!r}")
        machines = Machine.objects.administered_by(user).filter(clinic__name=clinic).order_by("pk")
        if not machines.exists():
            raise CommandError(f"{username!r} administers no machine of a clinic named {clinic!r}")
        for machine in machines:
            fit = enqueue_fit(machine, user, here=True)
            if fit is None:
                self.stdout.write(f"{machine.name}: a fit is already queued or running")
            elif fit.status != MachineFit.DONE:
                self.stdout.write(f"{machine.name}: fit v{fit.version} {fit.status}: {fit.error}")
            else:
                queued = f", {reprocess_machine(machine, user)} trials queued again" if fit.adopted else ""
                self.stdout.write(f"{machine.name}: fit v{fit.version} {fit.outcome}{queued}")
