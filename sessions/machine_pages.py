"""The machine page: its profile form, its dynamic-model fits and the actions on its trials."""

from __future__ import annotations

from django.contrib.auth.decorators import login_required
from django.core.exceptions import PermissionDenied
from django.shortcuts import get_object_or_404, redirect, render
from django.views.decorators.http import require_POST

import estimation
from patients.models import Machine, MachineFit
from patients.views import MachineForm

from .charts import fit_figure, to_json
from .dispatch import enqueue_fit, reprocess_machine
from .models import Trial


def _fit_rows(fit: MachineFit) -> list[dict]:
    """The pooled fit's scalar values with their jackknife standard errors, for the table."""
    pooled = fit.pooled or {}
    return [
        {"name": name, "value": pooled[name], "se": fit.standard_error.get(name)}
        for name in estimation.FITTED_FIELDS
        if isinstance(pooled.get(name), int | float)
    ]


@login_required
def machine_edit(request, pk: int):
    machine = get_object_or_404(Machine.objects.for_user(request.user).select_related("adopted_fit"), pk=pk)
    is_admin = Machine.objects.administered_by(request.user).filter(pk=pk).exists()
    if request.method == "POST" and not is_admin:
        raise PermissionDenied("only a clinic admin may change a machine")
    form = MachineForm(request.POST or None, request.FILES or None, instance=machine)
    if request.method == "POST" and form.is_valid():
        saved = form.save(commit=False)
        upload = form.cleaned_data.get("calibration_upload")
        if upload:
            saved.set_calibration(upload.name, upload.read())
        saved.save()
        return redirect("page-machine", pk=saved.pk)
    fits = list(machine.fits.select_related("created_by").order_by("-version")[:20])
    for fit in fits:
        fit.rows = _fit_rows(fit)
    latest = next((f for f in fits if f.status == MachineFit.DONE), None)
    context = {
        "form": form,
        "title": f"Machine {machine.name}",
        "machine": machine,
        "is_admin": is_admin,
        "fits": fits,
        "pending": next((f for f in fits if f.status in (MachineFit.QUEUED, MachineFit.RUNNING)), None),
        "instrumented": Trial.objects.instrumented().filter(machine=machine).count(),
        "chart": to_json(fit_figure(latest)) if latest and latest.held_out else None,
    }
    return render(request, "patients/machine.html", context)


def _administered_machine(request, pk: int) -> Machine:
    machine = get_object_or_404(Machine.objects.for_user(request.user), pk=pk)
    if not Machine.objects.administered_by(request.user).filter(pk=pk).exists():
        raise PermissionDenied("only a clinic admin may fit or re-process a machine")
    return machine


@login_required
@require_POST
def machine_fit(request, pk: int):
    enqueue_fit(_administered_machine(request, pk), request.user)  # a fit already pending shows on the page
    return redirect("page-machine", pk=pk)


@login_required
@require_POST
def machine_reprocess(request, pk: int):
    reprocess_machine(_administered_machine(request, pk), request.user)
    return redirect("page-machine", pk=pk)
