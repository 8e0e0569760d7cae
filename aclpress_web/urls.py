from django.contrib import admin
from django.urls import include, path
from django.views.generic import RedirectView
from drf_spectacular.views import SpectacularAPIView, SpectacularSwaggerView
from rest_framework.authtoken.views import obtain_auth_token
from rest_framework.routers import DefaultRouter

from patients.api.views import AuditEventViewSet, ClinicViewSet, MachineViewSet, PatientViewSet
from sessions.api.views import CohortSummaryView, SessionViewSet, TrialViewSet

router = DefaultRouter()
router.register("clinics", ClinicViewSet)
router.register("machines", MachineViewSet)
router.register("patients", PatientViewSet)
router.register("sessions", SessionViewSet)
router.register("trials", TrialViewSet)
router.register("audit", AuditEventViewSet, basename="audit")

urlpatterns = [
    path("", RedirectView.as_view(url="/api/v1/", permanent=False)),
    path("admin/", admin.site.urls),
    path("api-auth/", include("rest_framework.urls")),
    path("api/v1/auth/token/", obtain_auth_token, name="api-token"),
    path("api/v1/cohort/summary/", CohortSummaryView.as_view(), name="cohort-summary"),
    path("api/v1/", include(router.urls)),
    path("api/schema/", SpectacularAPIView.as_view(), name="schema"),
    path("api/docs/", SpectacularSwaggerView.as_view(url_name="schema"), name="api-docs"),
]
