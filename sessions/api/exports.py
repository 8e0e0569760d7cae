"""Files that leave the clinic: a patient's FHIR bundle and PDF report, the cohort's REDCap import.

Each download is audited as an export; errors are JSON even where a file was asked for.
"""

from __future__ import annotations

import io
import zipfile

from drf_spectacular.utils import OpenApiParameter, extend_schema
from rest_framework.exceptions import NotFound, ValidationError
from rest_framework.renderers import JSONRenderer
from rest_framework.response import Response
from rest_framework.views import APIView

from patients.api.base import ClinicScopedViewSet
from patients.api.query import StrictQueryMixin
from patients.models import AuditEvent, Patient, clinic_ids
from sessions.api.renderers import CSVFileRenderer, FHIRRenderer, PDFRenderer, ZipRenderer
from sessions.exports import attachment
from sessions.fhir import patient_bundle
from sessions.redcap import redcap_export
from sessions.report import progress_report


def requested_clinics(request) -> list[int]:
    """The caller's clinics, or the one ``?clinic=`` names (another clinic's id is a 404)."""
    ids = clinic_ids(request.user)
    wanted = request.query_params.get("clinic")
    if wanted is not None:
        if not wanted.isdigit() or int(wanted) not in ids:
            raise NotFound("no such clinic")
        ids = [int(wanted)]
    return ids


class PatientExportViewSet(ClinicScopedViewSet):
    """A patient's data leaving the clinic: ``/patients/{id}/fhir/`` and ``/patients/{id}/report.pdf``."""

    queryset = Patient.objects.select_related("clinic")
    patient_path = ""

    @extend_schema(responses={(200, "application/fhir+json"): dict, (200, "application/json"): dict})
    def fhir(self, request, pk=None):
        """An HL7 FHIR R4 ``collection`` Bundle: the Patient (code only) and an Observation per trial metric."""
        patient = self.get_object()
        self.audit(patient, AuditEvent.EXPORT, "FHIR bundle")
        return Response(patient_bundle(patient))

    @extend_schema(responses={(200, "application/pdf"): bytes})
    def report(self, request, pk=None):
        """The progress report for the surgeon, as PDF."""
        patient = self.get_object()
        self.audit(patient, AuditEvent.EXPORT, "PDF report")
        return attachment(progress_report(patient), f"aclpress-{patient.code}-report.pdf", PDFRenderer.media_type)

    def get_renderers(self):
        if self.action == "report":
            return [PDFRenderer()]
        return [FHIRRenderer(), JSONRenderer()]


class CohortRedcapView(StrictQueryMixin, APIView):
    """REDCap's longitudinal project of the caller's clinics (``?clinic=`` for one).

    A zip of the records, the data dictionary, the arms, the events and the instrument-event
    mapping by default; ``?file=records`` (or another of them) for one CSV.
    """

    renderer_classes = [ZipRenderer, CSVFileRenderer]
    FILES = ("records", "dictionary", "arms", "events", "mapping")
    query_parameters = {"get": ("clinic", "file")}

    @extend_schema(
        parameters=[OpenApiParameter("clinic", int), OpenApiParameter("file", str, enum=list(FILES))],
        responses={(200, "application/zip"): bytes, (200, "text/csv"): bytes},
    )
    def get(self, request):
        ids = requested_clinics(request)
        wanted = request.query_params.get("file")
        if wanted is not None and wanted not in self.FILES:
            raise ValidationError({"file": [f"must be one of {', '.join(self.FILES)}"]})
        files = redcap_export(ids)
        patients = Patient.objects.filter(clinic__in=ids, archived_at=None).only("pk", "clinic_id", "code")
        AuditEvent.record_many(request.user, patients, AuditEvent.EXPORT, "REDCap export")
        if wanted is not None:
            return attachment(files[wanted], f"aclpress_redcap_{wanted}.csv", "text/csv; charset=utf-8")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for name, body in files.items():
                archive.writestr(f"aclpress_redcap_{name}.csv", body)
        return attachment(buffer.getvalue(), "aclpress_redcap.zip", ZipRenderer.media_type)
