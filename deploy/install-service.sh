#!/usr/bin/env bash
# Install labelbot as a systemd service on the robot (run as root from a checkout).
#
#   deploy/install-service.sh [--prefix DIR] [--config FILE] [--kinect] [--root DIR] [--no-venv]
#
#   --prefix DIR   where labelbot goes (default /opt/labelbot): DIR/venv is a plain (not editable)
#                  install built from this checkout, DIR/README.md its documentation. Nothing else
#                  of the checkout is copied (no .git, no .venv).
#   --config FILE  the config to install as /etc/labelbot/labelbot.toml (default: keep an existing
#                  one, else the built-in defaults with datasets in /var/lib/labelbot/datasets).
#                  deploy/examples/kinect-rtabmap.toml is a starting point for a real robot.
#   --kinect       also install the Azure Kinect driver (needs the Azure Kinect SDK, see setup.sh)
#   --root DIR     stage everything below DIR instead of / (packaging, tests): no user, no chown,
#                  no systemctl
#   --no-venv      do not build DIR/venv (it must already hold bin/labelbot)
#
# The service is enabled and started only when `labelbot run --check-config` accepts the config.
# Exit codes: 0 installed (and started, when systemd runs), 1 failed, 2 usage,
#             3 installed but not started: the config does not validate (the message says why).
set -euo pipefail
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
prefix=/opt/labelbot
config=""
root=""
kinect=0
build_venv=1
usage() { sed -n '2,20p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) prefix="${2:?--prefix needs a directory}"; shift 2 ;;
    --config) config="${2:?--config needs a file}"; shift 2 ;;
    --root) root="${2:?--root needs a directory}"; shift 2 ;;
    --kinect) kinect=1; shift ;;
    --no-venv) build_venv=0; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "install-service.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$prefix" in /*) ;; *) echo "install-service.sh: --prefix must be an absolute path" >&2; exit 2 ;; esac
[ -z "$config" ] || [ -f "$config" ] || { echo "install-service.sh: --config $config: no such file" >&2; exit 2; }
[ -n "$root" ] || [ "$(id -u)" = 0 ] || { echo "install-service.sh: run as root (or stage with --root DIR)" >&2; exit 1; }
say() { printf '[install] %s\n' "$*"; }

dest="$root$prefix"
etc="$root/etc/labelbot"
unit="$root/etc/systemd/system/labelbot.service"
labelbot="$dest/venv/bin/labelbot"

if [ -z "$root" ]; then
  id labelbot >/dev/null 2>&1 || useradd --system --home-dir /var/lib/labelbot --shell /usr/sbin/nologin labelbot
  for g in plugdev audio video; do getent group "$g" >/dev/null || groupadd --system "$g"; done
fi

# --- labelbot into its own venv (a plain install, built from a copy of the sources) ----------------
mkdir -p "$dest"
if [ "$build_venv" = 1 ]; then
  args=(--venv "$dest/venv" --non-editable)
  [ "$kinect" = 1 ] && args+=(--kinect)
  bash "$src/deploy/setup.sh" "${args[@]}"
fi
[ -x "$labelbot" ] || { echo "install-service.sh: $labelbot is missing" >&2; exit 1; }
install -m 644 "$src/README.md" "$dest/README.md"

# --- the config ------------------------------------------------------------------------------------
mkdir -p "$etc" "$root/var/lib/labelbot"
if [ -n "$config" ]; then
  [ -f "$etc/labelbot.toml" ] && cp -p "$etc/labelbot.toml" "$etc/labelbot.toml.bak" && say "kept the old config as $etc/labelbot.toml.bak"
  install -m 644 "$config" "$etc/labelbot.toml"
elif [ ! -f "$etc/labelbot.toml" ]; then
  sed 's|^root = .*|root = "/var/lib/labelbot/datasets"|' "$src/service/config/default_config.toml" > "$etc/labelbot.toml"
  chmod 644 "$etc/labelbot.toml"
fi
[ -f "$etc/environment" ] || install -m 600 /dev/null "$etc/environment"  # AZURE_SPEECH_KEY=... (Azure speech)
[ -z "$root" ] && chown -R labelbot:labelbot /var/lib/labelbot

# --- the unit, pointing at this prefix --------------------------------------------------------------
mkdir -p "$(dirname "$unit")"
sed "s|/opt/labelbot|$prefix|g" "$src/deploy/labelbot.service" > "$unit"
screen_unit="$(dirname "$unit")/labelbot-screen.service"     # the robot's screen (docs/screen.md)
sed "s|/opt/labelbot|$prefix|g" "$src/deploy/labelbot-screen.service" > "$screen_unit"
chmod 644 "$unit" "$screen_unit"
say "installed $unit (labelbot in $dest/venv, config $etc/labelbot.toml)"

# --- start only a config that validates ------------------------------------------------------------
check=("$labelbot" run --config "$etc/labelbot.toml" --check-config)
if [ -z "$root" ] && command -v runuser >/dev/null; then
  check=(runuser -u labelbot -- "${check[@]}")  # as the service will run: its groups, its files
fi
if ! problem="$("${check[@]}" 2>&1)"; then
  echo "$problem" >&2
  echo "install-service.sh: not starting labelbot: the config does not validate." >&2
  echo "  edit $etc/labelbot.toml, check it with: $prefix/venv/bin/labelbot run --config /etc/labelbot/labelbot.toml --check-config" >&2
  echo "  then: systemctl enable --now labelbot" >&2
  exit 3
fi
say "$problem"
if [ -n "$root" ]; then
  say "staged below $root; not starting anything"
elif [ -d /run/systemd/system ]; then
  systemctl daemon-reload
  systemctl enable --now labelbot
  systemctl enable --now labelbot-screen   # http://127.0.0.1:8470/ on the robot's kiosk browser
  say "labelbot is running: journalctl -u labelbot -f, labelbot ctl status"
else
  say "systemd is not running here; start it later with: systemctl enable --now labelbot"
fi
