from django.contrib import admin

from .models import Clinic, Machine, Membership, Patient


@admin.register(Clinic)
class ClinicAdmin(admin.ModelAdmin):
    list_display = ["name", "symmetry_threshold_pct"]


@admin.register(Membership)
class MembershipAdmin(admin.ModelAdmin):
    list_display = ["user", "clinic", "role"]
    list_filter = ["clinic", "role"]


@admin.register(Machine)
class MachineAdmin(admin.ModelAdmin):
    list_display = ["name", "clinic", "calibration_sha256"]
    list_filter = ["clinic"]


@admin.register(Patient)
class PatientAdmin(admin.ModelAdmin):
    list_display = ["code", "clinic", "group", "involved_leg"]
    list_filter = ["clinic", "group"]
    search_fields = ["code"]
