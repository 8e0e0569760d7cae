from __future__ import annotations

import hashlib

from drf_spectacular.utils import OpenApiParameter, extend_schema
from rest_framework import mixins, status
from rest_framework.decorators import action
from rest_framework.exceptions import APIException, ValidationError
from rest_framework.parsers import MultiPartParser
from rest_framework.renderers import BrowsableAPIRenderer, JSONRenderer
from rest_framework.response import Response
from rest_framework.views import APIView

from estimation import InputError
from patients.api.base import AuditedMixin, ClinicScopedModelViewSet, ClinicScopedViewSet, Conflict
from patients.api.query import StrictQueryMixin
from patients.models import AuditEvent, Patient
from sessions.api.exports import requested_clinics
from sessions.api.filters import SessionFilter, TrialFilter
from sessions.api.renderers import C3DRenderer, CSVRenderer, cohort_rows, progress_rows
from sessions.api.serializers import SessionSerializer, TrialSerializer, TrialUploadSerializer
from sessions.bundles import SINGLE_FILES, accept_upload
from sessions.c3d import trial_c3d
from sessions.dispatch import enqueue
from sessions.exports import attachment
from sessions.models import Session, Trial, UploadKey
from sessions.progress import PEAKS, cached_cohort_summary, cached_patient_progress, parse_load, parse_peak

PEAK_HELP = (
    "which peak force fills peak_force_n: window (the paper's, the largest force of the set) or repeatable "
    "(the interquartile mean of the counted repetitions' peaks); window if absent"
)


class PatientProgressViewSet(ClinicScopedViewSet):
    """``GET /patients/{id}/progress/``: the patient's weekly series at one load and leg; ``?format=csv``."""

    queryset = Patient.objects.all()
    patient_path = ""
    renderer_classes = [JSONRenderer, BrowsableAPIRenderer, CSVRenderer]
    query_parameters = {"retrieve": ("load", "leg", "peak")}

    @extend_schema(
        parameters=[
            OpenApiParameter("load", float),
            OpenApiParameter("leg", str),
            OpenApiParameter("peak", str, enum=list(PEAKS), description=PEAK_HELP),
        ],
        responses={200: dict},
    )
    def retrieve(self, request, pk=None):
        """Default load 0.5, the involved leg and the paper's peak."""
        patient = self.get_object()
        try:
            load = parse_load(request.query_params.get("load"))
        except ValueError as exc:
            raise ValidationError({"load": str(exc)}) from None
        leg = request.query_params.get("leg")
        if leg not in (None, "left", "right"):
            raise ValidationError({"leg": "must be left or right"})
        try:
            peak = parse_peak(request.query_params.get("peak"))
        except ValueError as exc:
            raise ValidationError({"peak": str(exc)}) from None
        # The contract's peak_force_n is the paper's peak: a client that does not ask keeps it.
        document = cached_patient_progress(patient, load=load, leg=leg, peak=peak or "window")
        csv_export = request.accepted_renderer.format == "csv"
        self.audit(patient, AuditEvent.EXPORT if csv_export else AuditEvent.VIEW, "progress")
        return Response(progress_rows(document) if csv_export else document)


class SessionViewSet(ClinicScopedModelViewSet):
    queryset = Session.objects.select_related("patient")
    serializer_class = SessionSerializer
    filterset_class = SessionFilter
    ordering_fields = ["id", "date", "week"]
    patient_path = "patient"
    admin_actions = {"destroy"}


IDEMPOTENCY_HELP = (
    "any string of up to 255 printable characters; a retry with the same key answers with the "
    "trial the first request made (header Idempotent-Replayed: true) instead of a duplicate"
)


def _idempotency_key(request) -> str | None:
    key = request.headers.get("Idempotency-Key")
    if key is None:
        return None
    if not 0 < len(key) <= 255 or not key.isprintable():
        raise ValidationError({"Idempotency-Key": "must be 1 to 255 printable characters"})
    return key


class UnprocessableKey(APIException):
    status_code = 422
    default_code = "idempotency_key_reused"

    def __init__(self) -> None:
        super().__init__({"Idempotency-Key": ["was sent before with another body; use a new key for a new upload"]})


def upload_fingerprint(data) -> str:
    """SHA-256 over an upload's form fields and its files' contents, in field order.

    A retry of the same request gives the same digest whatever multipart boundary the client
    picks; another file, session or machine gives another.
    """
    digest = hashlib.sha256()
    for name in sorted(data):
        value = data[name]
        digest.update(name.encode() + b"\0")
        if hasattr(value, "chunks"):
            for chunk in value.chunks():
                digest.update(chunk)
            value.seek(0)
        else:
            digest.update(str(value).encode())
        digest.update(b"\0")
    return digest.hexdigest()


def input_error_response(exc: InputError) -> ValidationError:
    """A 400 naming the file (or form field) and the problem."""
    key = exc.file or exc.field or "bundle"
    return ValidationError({key: [str(exc)]})


class TrialViewSet(
    AuditedMixin,
    mixins.ListModelMixin,
    mixins.RetrieveModelMixin,
    mixins.DestroyModelMixin,
    ClinicScopedViewSet,
):
    queryset = Trial.objects.select_related("session")
    serializer_class = TrialSerializer
    filterset_class = TrialFilter
    ordering_fields = ["id", "created", "modified", "processed_at", "status"]
    patient_path = "session.patient"
    http_method_names = ["get", "post", "delete", "head", "options"]
    admin_actions = {"destroy"}
    # An upload is files: multipart only (a JSON body could not carry them).
    parser_classes = [MultiPartParser]

    @extend_schema(
        request=TrialUploadSerializer,
        parameters=[OpenApiParameter("Idempotency-Key", str, OpenApiParameter.HEADER, description=IDEMPOTENCY_HELP)],
        responses={201: TrialSerializer},
    )
    def create(self, request, *args, **kwargs):
        key = _idempotency_key(request)
        fingerprint = upload_fingerprint(request.data) if key is not None else ""
        if key is not None and (earlier := self._replay(key, fingerprint)) is not None:
            return earlier
        upload = TrialUploadSerializer(data=request.data, context={"request": request})
        upload.is_valid(raise_exception=True)
        data = upload.validated_data
        files = {k: data[k] for k in ("trial_json", *SINGLE_FILES) if data.get(k)}
        machine = data["session"].patient.clinic.machine_for(data.get("machine"))
        try:
            trial = accept_upload(data["session"], machine=machine, bundle=data.get("bundle"), files=files)
        except InputError as exc:
            raise input_error_response(exc) from exc
        if key is not None and not UploadKey.remember(request.user, key, trial, fingerprint=fingerprint):
            trial.delete()  # a concurrent retry with the same key won: answer with its trial
            return self._replay(key, fingerprint)
        enqueue(trial)
        trial.refresh_from_db()
        self.audit(trial, AuditEvent.UPLOAD)
        return Response(TrialSerializer(trial, context={"request": request}).data, status=status.HTTP_201_CREATED)

    def _replay(self, key: str, fingerprint: str) -> Response | None:
        """The answer to the first request with this key, if it made a trial the caller still sees.

        The same key with another body is a 422: the client reused a key, and replaying the first
        trial would hide that its second upload was never stored.
        """
        earlier = (
            UploadKey.objects.filter(user=self.request.user, key=key).values_list("trial_id", "fingerprint").first()
        )
        trial = self.get_queryset().filter(pk=earlier[0]).first() if earlier is not None else None
        if trial is None:
            return None
        if earlier[1] and earlier[1] != fingerprint:
            raise UnprocessableKey()
        body = TrialSerializer(trial, context={"request": self.request}).data
        return Response(body, status=status.HTTP_201_CREATED, headers={"Idempotent-Replayed": "true"})

    @extend_schema(request=None, responses={202: TrialSerializer})
    @action(detail=True, methods=["post"])
    def process(self, request, pk=None):
        trial = self.get_object()
        if trial.status == Trial.RUNNING:
            return Response({"detail": "the trial is being estimated now"}, status=status.HTTP_409_CONFLICT)
        enqueue(trial, reprocess=trial.current_run_id is not None or trial.status == Trial.FAILED)
        self.audit(trial, AuditEvent.CHANGE, f"trial {trial.pk} queued for estimation")
        trial.refresh_from_db()
        return Response(TrialSerializer(trial, context={"request": request}).data, status=status.HTTP_202_ACCEPTED)

    @extend_schema(responses={200: dict})
    @action(detail=True, methods=["get"])
    def results(self, request, pk=None):
        trial = self.get_object()
        if trial.status != Trial.DONE or trial.current_run is None:
            return Response(
                {"detail": f"no results while the trial is {trial.status}", "status": trial.status},
                status=status.HTTP_409_CONFLICT,
            )
        self.audit(trial, AuditEvent.VIEW, f"results of trial {trial.pk}")
        return Response(trial.current_run.document())

    @extend_schema(responses={(200, "application/octet-stream"): bytes})
    @action(detail=True, methods=["get"], renderer_classes=[C3DRenderer])
    def c3d(self, request, pk=None):
        """The trial as C3D: the triangulated joints as points; camera estimates, encoder and force plate as analogs."""
        trial = self.get_object()
        if trial.status != Trial.DONE or trial.current_run is None:
            raise Conflict(f"no results while the trial is {trial.status}")  # raised: errors render as JSON
        try:
            body = trial_c3d(trial)
        except (ValueError, InputError) as exc:
            raise Conflict(str(exc)) from exc
        self.audit(trial, AuditEvent.EXPORT, f"C3D of trial {trial.pk}")
        return attachment(body, f"aclpress-trial-{trial.pk}.c3d", C3DRenderer.media_type)


class CohortSummaryView(StrictQueryMixin, APIView):
    """Table I and the cohort trends over the caller's clinics (``?clinic=`` for one); ``?format=csv``."""

    renderer_classes = [JSONRenderer, BrowsableAPIRenderer, CSVRenderer]
    query_parameters = {"get": ("clinic",)}

    @extend_schema(parameters=[OpenApiParameter("clinic", int)], responses={200: dict})
    def get(self, request):
        document = cached_cohort_summary(requested_clinics(request))
        if request.accepted_renderer.format == "csv":
            return Response(cohort_rows(document))
        return Response(document)
