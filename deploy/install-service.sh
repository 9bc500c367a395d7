#!/usr/bin/env bash
# Install labelbot as a systemd service (run as root on the robot).
#   deploy/install-service.sh [PREFIX]     PREFIX defaults to /opt/labelbot
set -euo pipefail
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
prefix="${1:-/opt/labelbot}"
[ "$(id -u)" = 0 ] || { echo "install-service.sh: run as root" >&2; exit 1; }
id labelbot >/dev/null 2>&1 || useradd --system --home-dir /var/lib/labelbot --shell /usr/sbin/nologin labelbot
if [ "$src" != "$prefix" ]; then
  mkdir -p "$prefix"
  cp -a "$src/." "$prefix/"
fi
bash "$prefix/deploy/setup.sh"
mkdir -p /etc/labelbot /var/lib/labelbot
[ -f /etc/labelbot/labelbot.toml ] || {
  cp "$prefix/service/runtime/default_config.toml" /etc/labelbot/labelbot.toml
  sed -i 's|^root = .*|root = "/var/lib/labelbot/datasets"|' /etc/labelbot/labelbot.toml
}
[ -f /etc/labelbot/environment ] || install -m 600 /dev/null /etc/labelbot/environment  # AZURE_SPEECH_KEY=...
chown -R labelbot:labelbot /var/lib/labelbot
sed "s|/opt/labelbot|$prefix|g" "$prefix/deploy/labelbot.service" > /etc/systemd/system/labelbot.service
sed "s|/opt/labelbot|$prefix|g" "$prefix/deploy/labelbot-screen.service" > /etc/systemd/system/labelbot-screen.service
systemctl daemon-reload
systemctl enable --now labelbot
systemctl enable --now labelbot-screen   # the robot's screen, http://127.0.0.1:8470/ (docs/screen.md)
echo "labelbot installed; edit /etc/labelbot/labelbot.toml, then: systemctl restart labelbot"
