# Sourced by every script here: work from the repository root, and stop with one line
# when the hissd command is missing (a background start without the environment would
# otherwise fail silently into its log).
cd "$(dirname "${BASH_SOURCE[0]}")/.."
command -v hissd >/dev/null || {
  echo "$0: hissd is not on PATH; activate the environment it is installed in" >&2
  exit 2
}
