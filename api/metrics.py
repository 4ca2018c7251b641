"""A few Prometheus metrics, written out in the text exposition format (0.0.4).

No client library: a labelled counter, a labelled histogram and gauges read from
callbacks are all the service needs. :class:`MetricsMiddleware` counts every HTTP
request by method, route template (``/v1/objects/{object_id}``, never the raw path,
so ids do not blow up the label set) and status, and times it.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = [
    "CONTENT_TYPE",
    "Counter",
    "Gauge",
    "Histogram",
    "Metrics",
    "MetricsMiddleware",
    "RouteTemplates",
]

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"

#: Request latency buckets, seconds (a frame should take a few milliseconds).
LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _labels(names: tuple[str, ...], values: tuple[str, ...], extra: str = "") -> str:
    parts = [f'{n}="{_escape(v)}"' for n, v in zip(names, values, strict=True)]
    if extra:
        parts.append(extra)
    return "{" + ",".join(parts) + "}" if parts else ""


def _number(value: float) -> str:
    if math.isinf(value):
        return "+Inf" if value > 0 else "-Inf"
    if math.isnan(value):
        return "NaN"
    return repr(float(value)) if not float(value).is_integer() else str(int(value))


class Counter:
    """A monotonically increasing counter with labels."""

    def __init__(self, name: str, help: str, labels: tuple[str, ...] = ()) -> None:
        self.name, self.help, self.label_names = name, help, labels
        self._values: dict[tuple[str, ...], float] = {}
        self._lock = threading.Lock()

    def inc(self, *labels: str, amount: float = 1.0) -> None:
        with self._lock:
            self._values[labels] = self._values.get(labels, 0.0) + amount

    def value(self, *labels: str) -> float:
        return self._values.get(labels, 0.0)

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} counter"]
        with self._lock:
            items = sorted(self._values.items())
        lines += [f"{self.name}{_labels(self.label_names, k)} {_number(v)}" for k, v in items]
        return lines


class Histogram:
    """A cumulative histogram with labels."""

    def __init__(
        self,
        name: str,
        help: str,
        labels: tuple[str, ...] = (),
        buckets: tuple[float, ...] = LATENCY_BUCKETS,
    ) -> None:
        self.name, self.help, self.label_names = name, help, labels
        self.buckets = tuple(sorted(buckets))
        self._series: dict[tuple[str, ...], list[float]] = {}  # counts per bucket, +Inf, sum
        self._lock = threading.Lock()

    def observe(self, value: float, *labels: str) -> None:
        with self._lock:
            series = self._series.setdefault(labels, [0.0] * (len(self.buckets) + 2))
            for i, bound in enumerate(self.buckets):
                if value <= bound:
                    series[i] += 1
            series[-2] += 1
            series[-1] += value

    def render(self) -> list[str]:
        lines = [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} histogram"]
        with self._lock:
            items = sorted((k, list(v)) for k, v in self._series.items())
        for key, series in items:
            for bound, count in zip(self.buckets, series, strict=False):
                le = f'le="{_number(bound)}"'
                lines.append(
                    f"{self.name}_bucket{_labels(self.label_names, key, le)} {_number(count)}"
                )
            inf = _labels(self.label_names, key, 'le="+Inf"')
            lines.append(f"{self.name}_bucket{inf} {_number(series[-2])}")
            lines.append(f"{self.name}_sum{_labels(self.label_names, key)} {series[-1]!r}")
            lines.append(f"{self.name}_count{_labels(self.label_names, key)} {_number(series[-2])}")
        return lines


class Gauge:
    """A gauge whose value is read from a callback at scrape time."""

    def __init__(self, name: str, help: str, read: Callable[[], float]) -> None:
        self.name, self.help, self.read = name, help, read

    def render(self) -> list[str]:
        try:
            value = float(self.read())
        except Exception:  # a gauge must never break the scrape
            value = math.nan
        return [
            f"# HELP {self.name} {self.help}",
            f"# TYPE {self.name} gauge",
            f"{self.name} {_number(value)}",
        ]


class Metrics:
    """The service's metrics registry (``app.state.metrics``)."""

    def __init__(self) -> None:
        self.requests = Counter(
            "cgahand_http_requests_total",
            "HTTP requests by method, route template and status.",
            ("method", "route", "status"),
        )
        self.latency = Histogram(
            "cgahand_http_request_duration_seconds",
            "HTTP request latency by method and route template.",
            ("method", "route"),
        )
        self._extra: list[Any] = []

    def add(self, metric: Any) -> Any:
        """Register another metric (anything with ``render() -> list[str]``)."""
        self._extra.append(metric)
        return metric

    def gauge(self, name: str, help: str, read: Callable[[], float]) -> Gauge:
        """Register a callback gauge."""
        return self.add(Gauge(name, help, read))

    def render(self) -> str:
        lines: list[str] = []
        for metric in (self.requests, self.latency, *self._extra):
            lines += metric.render()
        return "\n".join(lines) + "\n"


class RouteTemplates:
    """Map a request path to its route template (``/v1/objects/{object_id}``).

    Built lazily, once, from a callable listing the templates (the app passes its
    OpenAPI paths plus the docs routes), so it does not depend on how a FastAPI
    version nests included routers.
    """

    def __init__(self, templates: Callable[[], Iterable[str | None]]) -> None:
        self._source = templates
        self._compiled: list[tuple[re.Pattern[str], str]] | None = None

    def __call__(self, path: str) -> str:
        if self._compiled is None:
            compiled = []
            for template in self._source():
                if template:
                    regex, _, _ = compile_path(template)
                    compiled.append((regex, template))
            self._compiled = compiled
        for regex, template in self._compiled:
            if regex.match(path):
                return template
        return "unmatched"


class MetricsMiddleware:
    """Count and time HTTP requests into a :class:`Metrics` registry."""

    def __init__(
        self, app: ASGIApp, metrics: Metrics, templates: Callable[[], Iterable[str | None]]
    ) -> None:
        self.app, self.metrics = app, metrics
        self.route_of = RouteTemplates(templates)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = 500
        start = time.perf_counter()

        async def recording_send(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, recording_send)
        finally:
            route = self.route_of(scope.get("path", ""))
            method = scope.get("method", "")
            self.metrics.requests.inc(method, route, str(status))
            self.metrics.latency.observe(time.perf_counter() - start, method, route)
