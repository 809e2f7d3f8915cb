/* The machine's floor of a control cycle, below any Python: a blocking recvfrom of a 40-byte datagram sent at
   RATE Hz from a forked process on loopback UDP, one 20-byte sendto back, nothing else; prints the process CPU per
   answered datagram (docs/cpu.md, "The machine's floor"). Build and run: gcc -O2 -o /tmp/wake_floor
   bench/wake_floor.c && /tmp/wake_floor 250 && /tmp/wake_floor 1000. Not part of make bench (no compiler needed). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <arpa/inet.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/resource.h>
#include <sys/wait.h>
static double now(void){struct timespec t;clock_gettime(CLOCK_MONOTONIC,&t);return t.tv_sec+t.tv_nsec*1e-9;}
static double cpu(void){struct timespec t;clock_gettime(CLOCK_PROCESS_CPUTIME_ID,&t);return t.tv_sec+t.tv_nsec*1e-9;}
int main(int argc,char**argv){double rate=atof(argv[1]),secs=4;int rx=socket(AF_INET,SOCK_DGRAM,0);struct sockaddr_in a={0};a.sin_family=AF_INET;a.sin_addr.s_addr=htonl(0x7f000001);
bind(rx,(void*)&a,sizeof a);socklen_t l=sizeof a;getsockname(rx,(void*)&a,&l);
if(fork()==0){int s=socket(AF_INET,SOCK_DGRAM,0);double t0=now();long k=0;char b[40]={0};for(;;){k++;double n=now(),d=t0+k/rate-n;if(d>0){struct timespec ts={(time_t)d,(long)((d-(time_t)d)*1e9)};nanosleep(&ts,0);}if(n-t0>secs+1)break;sendto(s,b,40,0,(void*)&a,sizeof a);}_exit(0);}
struct timeval tv={2,0};setsockopt(rx,SOL_SOCKET,SO_RCVTIMEO,&tv,sizeof tv);int tx=socket(AF_INET,SOCK_DGRAM,0);char buf[2048];struct sockaddr_in from;long n=0,n0=0;double c0=0;
for(;;){l=sizeof from;if(recvfrom(rx,buf,sizeof buf,0,(void*)&from,&l)<0)break;sendto(tx,buf,20,0,(void*)&from,l);n++;if(n==50){c0=cpu();n0=n;}}
printf("C blocking loop %g Hz: %.1f us CPU per cycle over %ld cycles\n",rate,(cpu()-c0)/(n-n0)*1e6,n-n0);wait(0);return 0;}
