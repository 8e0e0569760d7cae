from django.contrib import admin

from .models import EstimationRun, Session, Trial, TrialFile


@admin.register(Session)
class SessionAdmin(admin.ModelAdmin):
    list_display = ["patient", "week", "date"]
    list_filter = ["patient__clinic"]


class TrialFileInline(admin.TabularInline):
    model = TrialFile
    extra = 0
    readonly_fields = ["kind", "name", "original_name", "size", "sha256"]


@admin.register(Trial)
class TrialAdmin(admin.ModelAdmin):
    list_display = ["id", "session", "leg", "load_fraction_bw", "status", "processed_at"]
    list_filter = ["status", "session__patient__clinic"]
    inlines = [TrialFileInline]


@admin.register(EstimationRun)
class EstimationRunAdmin(admin.ModelAdmin):
    list_display = ["id", "trial", "status", "method", "pipeline_version", "started_at", "finished_at", "host"]
    list_filter = ["status", "method"]
    readonly_fields = ["result", "log"]
