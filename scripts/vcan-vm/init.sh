#!/bin/sh
# /init of the vcan VM (scripts/vcan-vm.sh builds the initramfs around it). Runs the scenarios on
# a real kernel vcan0 and prints everything the host judges between markers on the serial
# console: `@@BEGIN name` / base64 of a file / `@@END name`, and `@@ key value` facts. The host
# decides pass or fail; this script only runs and reports.
export PATH=/bin:/sbin:/usr/bin:/usr/sbin:/py/bin
/bin/busybox --install -s /bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev 2>/dev/null
mkdir -p /tmp /out && mount -t tmpfs tmp /tmp
dmesg -n 1 # kernel messages off the console: they would cut into the markers

say() { echo "@@ $*"; }
emit() { echo "@@BEGIN $1"; base64 < "$2"; echo "@@END $1"; }
uptime_cs() { read -r up _ < /proc/uptime; echo "${up%.*}${up#*.}"; } # centiseconds since boot
finish() {
    say "guest_uptime_cs $(uptime_cs)"
    say DONE
    sync
    reboot -f # -no-reboot: QEMU exits
}

say "boot_cs $(uptime_cs) kernel $(uname -r)"
for m in $(cat /modules/order); do
    insmod "/modules/$m.ko" || say "FAIL insmod $m"
done
if ! { ip link add dev vcan0 type vcan && ip link set up vcan0; }; then
    say "FAIL vcan0 could not be created"
    finish
fi
say "vcan0 up: $(cat /sys/class/net/vcan0/type) (280 = ARPHRD_CAN)"

BLOB=/data/door_int8.blob
tx_packets() { cat "/sys/class/net/$1/statistics/tx_packets"; } # every frame sent on it, by anyone

# Starts firmware-sim on vcan0 with can-utils' candump capturing the detector frames (0x090).
# The step and silence timers get room (TCG is slow), as in tools/tests/test_e2e_trained.py;
# the alarm-reset policy is `offline`'s, so the frames compare one to one.
monitor_start() {
    say "phase $1 start_cs $(uptime_cs)"
    candump -L vcan0,090:7FF > "/out/$1.cap" 2> "/out/$1.candump.err" &
    CD=$!
    firmware-sim run --blob "$BLOB" --bus vcan0 --json --alarm-reset per-episode \
        --step-timeout-ms 2000 --silence-timeout-ms 8000 > "/out/$1.fw" 2> "/out/$1.fw.err" &
    FW=$!
    i=0
    while ! grep -q '"listening"' "/out/$1.fw" 2>/dev/null; do
        i=$((i + 1))
        if [ $i -gt 100 ] || ! kill -0 $FW 2>/dev/null; then say "FAIL $1: firmware-sim did not start"; break; fi
        sleep 0.1
    done
    say "phase $1 listening_cs $(uptime_cs)"
}

# Waits for $2 captured detector frames (at most 15 s), lets stragglers in, stops both.
monitor_stop() {
    i=0
    while [ "$(wc -l < "/out/$1.cap")" -lt "$2" ] && [ $i -lt 150 ]; do
        i=$((i + 1))
        sleep 0.1
    done
    sleep 0.3 # any extra frame would arrive now and count as a mismatch
    kill -INT $FW 2>/dev/null
    wait $FW
    say "rc $1 $?"
    kill $CD 2>/dev/null
    wait $CD 2>/dev/null
    emit "$1.cap" "/out/$1.cap"
    emit "$1.fw" "/out/$1.fw"
    emit "$1.fw.err" "/out/$1.fw.err"
}

# a. The SocketCAN end-to-end test: can-utils' canplayer replays each recorded episode at its
#    recorded pace (20 Hz), then sensor-stream sends the same episodes from their episode file
#    flat out (--fast: ~7.7k frames/s, a saturated 1 Mbit/s bus). For the burst the sockets get a
#    1 MiB receive buffer: at the kernel's default (212,992 B, ~270 CAN frames) a guest on TCG
#    drops part of a 600-frame burst before firmware-sim's receive thread reads it (see c).
RMEM_DEFAULT=$(cat /proc/sys/net/core/rmem_default)
for ep in normal faulty; do
    n=$(cat "/data/$ep.n")
    monitor_start "player-$ep"
    t=$(uptime_cs)
    canplayer -I "/data/$ep.log" vcan0=vcan0 2> "/out/player-$ep.err"
    say "sender player-$ep rc $? frames $(wc -l < "/data/$ep.log") cs $(($(uptime_cs) - t))"
    monitor_stop "player-$ep" "$n"

    echo 1048576 > /proc/sys/net/core/rmem_default
    monitor_start "stream-$ep"
    t=$(uptime_cs)
    sensor-stream --bus vcan0 --episodes "/data/$ep.safetensors" --fast 2> "/out/stream-$ep.err"
    say "sender stream-$ep rc $? cs $(($(uptime_cs) - t)) $(tr '\n' ' ' < "/out/stream-$ep.err")"
    monitor_stop "stream-$ep" "$n"
    # python-can's socketcan interface as the sender, with candump's capture and the counters
    # judged: the normal episode (pytest's run of test_e2e_trained.py in e. replays both
    # episodes through python-can too, judged by the test itself).
    if [ -x /py/bin/python3 ] && [ "$ep" = normal ]; then
        monitor_start "pycan-$ep"
        t=$(uptime_cs)
        PYTHONHOME=/py PYTHONPATH=/py/site-packages PYTHONDONTWRITEBYTECODE=1 \
            python3 /data/replay.py --interface socketcan --channel vcan0 --fast "/data/$ep.log" 2> "/out/pycan-$ep.err"
        say "sender pycan-$ep rc $? cs $(($(uptime_cs) - t)) $(cat /py/version): $(tr '\n' ' ' < "/out/pycan-$ep.err")"
        monitor_stop "pycan-$ep" "$n"
    fi
    echo "$RMEM_DEFAULT" > /proc/sys/net/core/rmem_default
done
[ -f /data/no-python ] && say "pycan absent: $(cat /data/no-python)"

# d. Link faults on a real bus, every frame accounted: the episodes scripts/vcan-vm/linkfault.py
#    wrote on the host, played by canplayer (1 ms apart) onto vcan1 (log interface `clean`) and
#    vcan2 (`lossy`), routed to firmware-sim's vcan0 by the kernel's CAN gateway (can-gw, can-utils'
#    cangw; -e: echoed, as vcan needs). vcan3 stays down: frames routed there are counted dropped
#    by the gateway. Reported per phase: the frames each interface sent (statistics/tx_packets,
#    vcan0's from before firmware-sim opened its socket to after it exited) and `cangw -L`.
ip link add dev vcan1 type vcan && ip link set up vcan1 &&
    ip link add dev vcan2 type vcan && ip link set up vcan2 &&
    ip link add dev vcan3 type vcan || say "FAIL vcan1-3 could not be created"
link_phase() { # name (the cangw rules in place)
    n=$(cat "/data/$1.n")
    t0=$(tx_packets vcan0) a0=$(tx_packets vcan1) b0=$(tx_packets vcan2)
    monitor_start "$1"
    t=$(uptime_cs)
    canplayer -t -g 1 -I "/data/$1.play.log" vcan1=clean vcan2=lossy 2> "/out/$1.player.err"
    say "sender $1 rc $? frames $(grep -c . "/data/$1.play.log") cs $(($(uptime_cs) - t))"
    monitor_stop "$1" "$n"
    say "bus $1 vcan0_tx $(($(tx_packets vcan0) - t0)) vcan1_tx $(($(tx_packets vcan1) - a0)) vcan2_tx $(($(tx_packets vcan2) - b0))"
    cangw -L > "/out/$1.gw" 2>&1
    emit "$1.gw" "/out/$1.gw"
    cangw -F
}
#    link-drop: vcan1 forwards everything; vcan2 forwards all but IMU node 2 (0x183), which goes
#    to the down vcan3.
cangw -F
cangw -A -s vcan1 -d vcan0 -e && cangw -A -s vcan2 -d vcan0 -e -f 183~7FF &&
    cangw -A -s vcan2 -d vcan3 -e -f 183:7FF || say "FAIL cangw rules for link-drop"
link_phase link-drop
#    link-reorder: the reordered, duplicated, padded episode through a forward-everything rule.
cangw -A -s vcan1 -d vcan0 -e || say "FAIL cangw rule for link-reorder"
link_phase link-reorder

# e. tools/tests/test_e2e_trained.py's SocketCAN case, the file as it is, run by pytest from the
#    test .venv (copied to /py) in the workspace-shaped /ws (vcan-vm.sh): it replays the SAC-driven
#    episodes the same file recorded on the host ($E2E_TRAINED_LOGS; the guest has no
#    host-trainer) with python-can into `firmware-sim run --bus vcan0`.
if [ -d /ws ]; then
    say "phase pytest start_cs $(uptime_cs)"
    t=$(uptime_cs)
    (cd /ws && CARGO_TARGET_DIR=/ws/target E2E_TRAINED_LOGS=/ws/e2e-logs PYTHONHOME=/py PYTHONPATH=/py/site-packages \
        PYTHONDONTWRITEBYTECODE=1 python3 -m pytest -q -rs -p no:cacheprovider \
        --durations=4 "tools/tests/test_e2e_trained.py::test_trained_detector_end_to_end[socketcan]" \
        > /out/pytest.txt 2>&1)
    rc=$?
    say "pytest rc $rc cs $(($(uptime_cs) - t)) $(cat /ws/pytest-version)"
    emit pytest.txt /out/pytest.txt
fi
[ -f /data/no-pytest ] && say "pytest absent: $(cat /data/no-pytest)"

# b. Interface loss: vcan0 goes down under a running monitor, once while frames flow and once
#    with the bus idle. firmware-sim must end with an error (or keep reporting), never hang
#    silently; the host reads what it did.
loss() { # name, sender running (1/0)
    monitor_start "$1"
    CP=
    if [ "$2" = 1 ]; then
        canplayer -I /data/normal.log vcan0=vcan0 2> "/out/$1.player.err" &
        CP=$!
    fi
    sleep 1
    t=$(uptime_cs)
    ip link set vcan0 down
    i=0
    while kill -0 $FW 2>/dev/null && [ $i -lt 50 ]; do
        i=$((i + 1))
        sleep 0.1
    done
    if kill -0 $FW 2>/dev/null; then
        say "loss $1 still_running_after_cs $(($(uptime_cs) - t))"
        ip link set vcan0 up
        sleep 1
        say "loss $1 after_up_running $(kill -0 $FW 2>/dev/null && echo yes || echo no)"
        kill -INT $FW 2>/dev/null
        wait $FW
        say "loss $1 rc_after_sigint $?"
    else
        wait $FW
        say "loss $1 exited_rc $? after_cs $(($(uptime_cs) - t))"
        ip link set vcan0 up
    fi
    [ -n "$CP" ] && { kill $CP 2>/dev/null; wait $CP 2>/dev/null; }
    kill $CD 2>/dev/null
    wait $CD 2>/dev/null
    emit "$1.cap" "/out/$1.cap"
    emit "$1.fw" "/out/$1.fw"
    emit "$1.fw.err" "/out/$1.fw.err"
}
loss loss-busy 1
loss loss-idle 0

# c. Accounting under overload: cangen floods vcan0 with frames of an ID no sensor uses, at the
#    default socket buffer; every frame sent on vcan0 (statistics/tx_packets: cangen's and
#    firmware-sim's own) must be in firmware-sim's counters (processed, rx_overflow,
#    kernel_dropped: the kernel's SO_RXQ_OVFL count on its socket, rx_unread_at_stop) or in the
#    kernel's input backlog drops (/proc/net/softnet_stat), which are reported beside them.
backlog_drops() { s=0; while read -r _ d _; do s=$((s + 0x$d)); done < /proc/net/softnet_stat; echo $s; }
t0=$(tx_packets vcan0)
monitor_start burst
FLOOD=3000
b0=$(backlog_drops)
cangen vcan0 -g 0 -I 7F0 -L 8 -D i -n $FLOOD 2> /out/burst.cangen.err
say "sender burst rc $? frames $FLOOD"
sleep 1
kill -INT $FW 2>/dev/null
wait $FW
say "rc burst $?"
kill $CD 2>/dev/null
wait $CD 2>/dev/null
say "burst sent $FLOOD backlog_drops $(($(backlog_drops) - b0)) vcan0_tx $(($(tx_packets vcan0) - t0))"
emit burst.fw /out/burst.fw

finish
