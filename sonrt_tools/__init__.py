"""The operator's tools: the `sonrt` CLI and its commands, the launcher and the service runner, the
harness that starts a cell for tests and benchmarks, the demo, the evaluation campaigns, the REST client,
secure init and health. Above the services (no service imports any of it); the runtime the services
import is `sonrt`."""
