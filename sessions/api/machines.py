"""A machine's dynamic-model fits and the re-processing of its trials, for clinic admins."""

from __future__ import annotations

from drf_spectacular.utils import extend_schema, inline_serializer
from rest_framework import serializers, status
from rest_framework.response import Response

from patients.api.base import ClinicScopedViewSet, Conflict
from patients.api.serializers import MachineFitSerializer
from patients.models import Machine
from sessions.dispatch import enqueue_fit, reprocess_machine

REPROCESSED = inline_serializer("Reprocessed", {"queued": serializers.IntegerField()})


class MachineFitViewSet(ClinicScopedViewSet):
    """A machine's dynamic-model fits: ``POST /machines/{id}/fit/``, ``GET .../fits/``, ``POST .../reprocess/``.

    Fitting and re-processing are a clinic admin's; another clinic's machine is a 404.
    """

    queryset = Machine.objects.all()
    serializer_class = MachineFitSerializer  # what OPTIONS describes
    admin_actions = {"fit", "reprocess"}

    @extend_schema(request=None, responses={202: MachineFitSerializer})
    def fit(self, request, pk=None):
        """Queue a new fit of the machine's dynamic model from the clinic's instrumented trials."""
        machine = self.get_object()
        fit = enqueue_fit(machine, request.user)
        if fit is None:
            raise Conflict("a fit of this machine is already queued or running")
        return Response(MachineFitSerializer(fit).data, status=status.HTTP_202_ACCEPTED)

    @extend_schema(responses={200: MachineFitSerializer(many=True)})
    def fits(self, request, pk=None):
        """Every version of the machine's fit, newest first."""
        machine = self.get_object()
        fits = machine.fits.select_related("created_by").order_by("-version")
        return Response(MachineFitSerializer(fits, many=True).data)

    @extend_schema(request=None, responses={202: REPROCESSED})
    def reprocess(self, request, pk=None):
        """Queue every trial of the machine again (behind new uploads), to use its adopted fit."""
        queued = reprocess_machine(self.get_object(), request.user)
        return Response({"queued": queued}, status=status.HTTP_202_ACCEPTED)
