/* A libspnav client for the tests: connect as any program would (spnav_open honours
 * SPNAV_SOCKET), report the protocol and the device name, then print every event,
 * one per line, until killed or until it has printed --count events.
 *
 *   spnav_events [--no-read] [--v0-sens S] [--count N]
 *
 * Output lines:
 *   proto P              spnav_protocol()
 *   name N TEXT          spnav_dev_name() (N = its return value)
 *   ready                about to read events
 *   m x y z rx ry rz period
 *   b press bnum
 * --no-read: connect, print "ready", then never read (a stalled client).
 * --v0-sens: skip nothing, but call spnav_sensitivity(S) (protocol 0 sends a float).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <sys/select.h>
#include <spnav.h>

int main(int argc, char **argv)
{
	int i, count = -1, no_read = 0, printed = 0;
	double sens = 0.0;
	char name[256];
	spnav_event ev;

	for(i = 1; i < argc; i++) {
		if(strcmp(argv[i], "--no-read") == 0) no_read = 1;
		else if(strcmp(argv[i], "--count") == 0 && i + 1 < argc) count = atoi(argv[++i]);
		else if(strcmp(argv[i], "--v0-sens") == 0 && i + 1 < argc) sens = atof(argv[++i]);
	}
	setvbuf(stdout, NULL, _IOLBF, 0);
	if(spnav_open() == -1) {
		fprintf(stderr, "spnav_open failed\n");
		return 1;
	}
	printf("proto %d\n", spnav_protocol());
	if(spnav_protocol() >= 1) {
		int n = spnav_dev_name(name, sizeof name);
		printf("name %d %s\n", n, n >= 0 ? name : "");
	}
	if(sens != 0.0) {
		printf("sens %d\n", spnav_sensitivity(sens));
	}
	printf("ready\n");
	if(no_read) {
		for(;;) pause();
	}
	while(count < 0 || printed < count) {
		fd_set rd;
		int fd = spnav_fd();
		FD_ZERO(&rd);
		FD_SET(fd, &rd);
		if(select(fd + 1, &rd, NULL, NULL, NULL) <= 0) continue;
		while(spnav_poll_event(&ev)) {
			if(ev.type == SPNAV_EVENT_MOTION) {
				printf("m %d %d %d %d %d %d %u\n", ev.motion.x, ev.motion.y, ev.motion.z,
						ev.motion.rx, ev.motion.ry, ev.motion.rz, ev.motion.period);
			} else if(ev.type == SPNAV_EVENT_BUTTON) {
				printf("b %d %d\n", ev.button.press, ev.button.bnum);
			} else {
				printf("e %d\n", ev.type);
			}
			printed++;
		}
	}
	spnav_close();
	return 0;
}
