from django.contrib.auth import get_user_model
from django.contrib.auth.password_validation import validate_password
from django.core.exceptions import ValidationError
from django.core.management.base import BaseCommand, CommandError
from django.db import transaction

from patients.models import Clinic, Membership


class Command(BaseCommand):
    help = "Create a clinic user (and the clinic if it is new); --admin makes them a clinic admin."

    def add_arguments(self, parser):
        parser.add_argument("clinic")
        parser.add_argument("username")
        parser.add_argument("--password", required=True)
        parser.add_argument("--admin", action="store_true")

    @transaction.atomic
    def handle(self, clinic, username, password, admin, **options):
        clinic_obj, created = Clinic.objects.get_or_create(name=clinic)
        user, _ = get_user_model().objects.get_or_create(username=username)
        try:
            validate_password(password, user)  # the configured validators, as the admin's forms run them
        except ValidationError as exc:
            raise CommandError("--password: " + " ".join(exc.messages)) from exc
        user.set_password(password)
        user.is_staff = user.is_staff or admin
        user.save()
        role = Membership.ADMIN if admin else Membership.THERAPIST
        Membership.objects.update_or_create(user=user, clinic=clinic_obj, defaults={"role": role})
        self.stdout.write(f"{username} is {role} of {clinic_obj}{' (new clinic)' if created else ''}")
