from django.contrib import admin
from django.urls import include, path
from drf_spectacular.views import SpectacularAPIView, SpectacularRedocView, SpectacularSwaggerView
from rest_framework.routers import DefaultRouter

from aclpress_web.health import healthz
from patients import views as patient_views
from patients.api.auth import TokenView
from patients.api.views import AuditEventViewSet, ClinicViewSet, MachineViewSet, MembershipViewSet, PatientViewSet
from sessions import machine_pages
from sessions import pages as session_pages
from sessions import views as session_views
from sessions.api.exports import CohortRedcapView, PatientExportViewSet
from sessions.api.machines import MachineFitViewSet
from sessions.api.views import CohortSummaryView, PatientProgressViewSet, SessionViewSet, TrialViewSet

router = DefaultRouter()
router.register("clinics", ClinicViewSet)
router.register("machines", MachineViewSet)
router.register("patients", PatientViewSet)
router.register("sessions", SessionViewSet)
router.register("trials", TrialViewSet)
router.register("audit", AuditEventViewSet, basename="audit")
router.register("members", MembershipViewSet, basename="member")

urlpatterns = [
    path("healthz", healthz, name="healthz"),
    path("", session_pages.patient_list, name="page-patients"),
    path("patients/<int:pk>/", session_pages.patient_detail, name="page-patient"),
    path("patients/new/", patient_views.patient_edit, name="page-patient-new"),
    path("patients/<int:pk>/edit/", patient_views.patient_edit, name="page-patient-edit"),
    path("machines/<int:pk>/", machine_pages.machine_edit, name="page-machine"),
    path("machines/<int:pk>/fit/", machine_pages.machine_fit, name="page-machine-fit"),
    path("machines/<int:pk>/reprocess/", machine_pages.machine_reprocess, name="page-machine-reprocess"),
    path("patients/<int:patient_pk>/sessions/new/", session_views.session_edit, name="page-session-new"),
    path("patients/<int:patient_pk>/sessions/<int:pk>/", session_views.session_edit, name="page-session-edit"),
    path("trials/<int:pk>/", session_views.trial_detail, name="page-trial"),
    path("trials/<int:pk>/rerun/", session_views.trial_rerun, name="page-trial-rerun"),
    path("trials/<int:pk>/geometry.json", session_views.trial_geometry, name="page-trial-geometry"),
    path("trials/<int:pk>/repetitions.csv", session_views.trial_repetitions_csv, name="page-trial-repetitions-csv"),
    path("trials/<int:pk>/overlays/<int:file_id>/", session_views.trial_overlay, name="page-trial-overlay"),
    path("cohort/", session_pages.cohort, name="page-cohort"),
    path("upload/", session_views.upload, name="page-upload"),
    path("upload/advanced/", session_views.upload_advanced, name="page-upload-advanced"),
    path("accounts/", include("django.contrib.auth.urls")),
    path("admin/", admin.site.urls),
    path("api-auth/", include("rest_framework.urls")),
    path("api/v1/auth/token/", TokenView.as_view(), name="api-token"),
    path("api/v1/cohort/summary/", CohortSummaryView.as_view(), name="cohort-summary"),
    path(
        "api/v1/patients/<int:pk>/progress/",
        PatientProgressViewSet.as_view({"get": "retrieve"}),
        name="patient-progress",
    ),
    path("api/v1/cohort/redcap/", CohortRedcapView.as_view(), name="cohort-redcap"),
    path("api/v1/machines/<int:pk>/fit/", MachineFitViewSet.as_view({"post": "fit"}), name="machine-fit"),
    path("api/v1/machines/<int:pk>/fits/", MachineFitViewSet.as_view({"get": "fits"}), name="machine-fits"),
    path(
        "api/v1/machines/<int:pk>/reprocess/",
        MachineFitViewSet.as_view({"post": "reprocess"}),
        name="machine-reprocess",
    ),
    path("api/v1/patients/<int:pk>/fhir/", PatientExportViewSet.as_view({"get": "fhir"}), name="patient-fhir"),
    path("api/v1/patients/<int:pk>/report.pdf", PatientExportViewSet.as_view({"get": "report"}), name="patient-report"),
    path("api/v1/", include(router.urls)),
    path("api/schema/", SpectacularAPIView.as_view(), name="schema"),
    path("api/docs/", SpectacularSwaggerView.as_view(url_name="schema"), name="api-docs"),
    path(
        "api/redoc/", SpectacularRedocView.as_view(url_name="schema", template_name="api/redoc.html"), name="api-redoc"
    ),
]

handler404 = "aclpress_web.errors.not_found"
handler500 = "aclpress_web.errors.server_error"
