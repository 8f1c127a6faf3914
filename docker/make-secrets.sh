#!/usr/bin/env sh
# Makes the secrets of a protected deployment (README, Access) in DIR (default: ./secrets), each a
# file whose first line is the secret. DIR is entered by its owner only; the files in it are
# readable (mode 644) so that docker compose, which bind-mounts them with their modes, lets the
# container's unprivileged user read them:
#   api_token            the HTTP bearer token
#   signing_passphrase   the MAVLink 2 signing passphrase (the key is its SHA-256)
#   zenoh_users          Zenoh's user/password dictionary (user:password lines) for the users
#                        server, operator (may change the simulation) and viewer (may only read)
#   zenoh_<user>         each user's password alone (for --zenoh-password-file, --password-file)
#   ray_auth_token       the token every node of the campaign cluster (docker/campaign.yaml) and
#                        its driver present: Ray refuses a node or a driver without it
# Existing files are kept, so running it again changes nothing.
set -eu
dir=${1:-secrets}
mkdir -p "$dir"
chmod 700 "$dir"
umask 022
secret() { head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n'; }
for name in api_token signing_passphrase zenoh_server zenoh_operator zenoh_viewer; do
    [ -s "$dir/$name" ] || { secret > "$dir/$name"; echo >> "$dir/$name"; }
done
# As `ray get-auth-token --generate` makes one: 32 random bytes in hex.
[ -s "$dir/ray_auth_token" ] || head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$dir/ray_auth_token"
if [ ! -s "$dir/zenoh_users" ]; then
    for user in server operator viewer; do
        printf '%s:%s\n' "$user" "$(head -n 1 "$dir/zenoh_$user")"
    done > "$dir/zenoh_users"
fi
echo "secrets in $dir: api_token signing_passphrase zenoh_users zenoh_server zenoh_operator zenoh_viewer ray_auth_token"
