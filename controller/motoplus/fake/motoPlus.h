/* A stand-in for the MotoPlus SDK's motoPlus.h, written for this project from the API's
 * public declarations, so that motoplus/peg_motoplus.c compiles (and is checked with
 * -Werror) on a machine without the SDK. It declares only what that file uses, as public
 * MotoPlus code declares and calls it (docs/controller.md names the source of each); the
 * numeric values of enums and constants no public source gives are placeholders. The SDK's
 * own header replaces it when building for the YRC1000. */
#ifndef PEG_FAKE_MOTOPLUS_H
#define PEG_FAKE_MOTOPLUS_H

#include <netinet/in.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <sys/time.h>

typedef int STATUS;
typedef long LONG;
typedef unsigned long ULONG;
typedef unsigned short USHORT;
typedef short SHORT;
typedef unsigned char UCHAR;
typedef unsigned int BITSTRING;
typedef unsigned long CTRLG_T;
typedef int (*FUNCPTR)(int, int, int, int, int, int, int, int, int, int);

#define ERROR (-1)
/* task priorities: an interpolation-clock task (mpClkAnnounce), the normal one */
#define MP_PRI_IP_CLK_TAKE 1
#define MP_PRI_TIME_NORMAL 3
#define MP_STACK_SIZE 0x2000
#define NO_WAIT 0
#define WAIT_FOREVER (-1)
#define MP_INTERPOLATION_CLK 1
#define mpExitUsrRoot ((void)0)
#define MP_GRP_AXES_NUM 8
#define MAX_PULSE_AXES 8

typedef struct {
    CTRLG_T sCtrlGrp;
} MP_CTRL_GRP_SEND_DATA;

typedef struct {
    LONG lPos[MAX_PULSE_AXES];
} MP_FB_PULSE_POS_RSP_DATA;

typedef struct {
    long x, y, z;     /* µm */
    long rx, ry, rz;  /* 0.0001 deg */
    long ex1, ex2;
} MP_COORD;

typedef union {
    MP_COORD coord;
    long joint[MP_GRP_AXES_NUM];
} MP_POS;

typedef enum { MP_MOV_NOP_TYPE, MP_MOVJ_TYPE, MP_MOVL_TYPE, MP_MOVC_TYPE } MP_INTP_TYPE;
typedef enum { MP_PULSE_TYPE, MP_ANGLE_TYPE, MP_BASE_TYPE, MP_ROBOT_TYPE, MP_USER_TYPE } MP_COORD_TYPE;

typedef struct {
    int id;
    MP_INTP_TYPE intp;
    MP_POS dst;
    MP_POS aux;
} MP_TARGET;

typedef struct {
    long vj; /* 0.01 % */
    long v;  /* 0.1 mm/s */
    long vr; /* 0.1 deg/s */
} MP_SPEED;

#define MP_FCS_AXES_NUM 6
typedef int MP_FCS_AXES_DATA[MP_FCS_AXES_NUM];
typedef enum { MP_FCS_R1ID = 0, MP_FCS_R2ID } MP_FCS_ROB_ID;
enum { FCS_BASE_TYPE, FCS_ROBO_TYPE, FCS_TOOL_TYPE, FCS_USER_TYPE, FCS_SENS_TYPE, FCS_FLANGE_TYPE };
#define FCS_CART_AXES_MASK 0x3f
#define E_FCS_SUCCESS 0

/* variables (B, I, D, ...): type and index; the value for a write */
enum { MP_RESTYPE_VAR_B = 1, MP_RESTYPE_VAR_I, MP_RESTYPE_VAR_D, MP_RESTYPE_VAR_R };
typedef struct {
    USHORT usType;
    USHORT usIndex;
} MP_VAR_INFO;
typedef struct {
    USHORT usType;
    USHORT usIndex;
    LONG ulValue;
} MP_VAR_DATA;

typedef struct {
    ULONG ulAddr;
} MP_IO_INFO;

/* byte order (a no-op on a big-endian controller, a swap on the others) */
#define mpHtons(x) htons(x)
#define mpHtonl(x) htonl(x)
#define mpNtohs(x) ntohs(x)
#define mpNtohl(x) ntohl(x)

int mpCreateTask(int priority, int stack_size, FUNCPTR entry, int a1, int a2, int a3, int a4, int a5, int a6,
                 int a7, int a8, int a9, int a10);
int mpSocket(int domain, int type, int protocol);
int mpBind(int s, struct sockaddr *name, int namelen);
int mpRecvFrom(int s, char *buf, int len, int flags, struct sockaddr *from, int *fromlen);
int mpSendTo(int s, const char *buf, int len, int flags, struct sockaddr *to, int tolen);
int mpSelect(int width, fd_set *read_fds, fd_set *write_fds, fd_set *except_fds, struct timeval *timeout);
int mpClkAnnounce(int clock);
int mpGetRtc(void); /* the length of one system tick, ms (not a time) */
ULONG tickGet(void); /* VxWorks tickLib: system ticks since boot (not in the SDK's header) */
LONG mpGetVarData(MP_VAR_INFO *sData, LONG *rData, LONG num);
LONG mpPutVarData(MP_VAR_DATA *sData, LONG num);
LONG mpReadIO(MP_IO_INFO *sData, USHORT *rData, LONG num);
int mpSetAlarm(short alm_code, char *alm_msg, UCHAR sub_code);
LONG mpGetFBPulsePos(MP_CTRL_GRP_SEND_DATA *send, MP_FB_PULSE_POS_RSP_DATA *rsp);
int mpConvFBPulseToPulse(unsigned int grp_no, long fbpulse[MP_GRP_AXES_NUM], long pulse[MP_GRP_AXES_NUM]);
int mpConvPulseToAngle(unsigned int grp_no, long pulse[MP_GRP_AXES_NUM], long angle[MP_GRP_AXES_NUM]);
int mpConvAxesToCartPos(unsigned int grp_no, long angle[MP_GRP_AXES_NUM], unsigned int tool_no,
                        BITSTRING *fig_ctrl, MP_COORD *coord);
int mpFcsStartMeasuring(MP_FCS_ROB_ID rob_id, int reset_time, MP_FCS_AXES_DATA offset_data);
int mpFcsGetForceData(MP_FCS_ROB_ID rob_id, int coord_type, int uf_no, MP_FCS_AXES_DATA sens_data);
int mpFcsStartImp(MP_FCS_ROB_ID rob_id, MP_FCS_AXES_DATA m, MP_FCS_AXES_DATA d, MP_FCS_AXES_DATA k, int coord_type,
                  int uf_no, BITSTRING cart_axes, BITSTRING option_ctrl);
int mpFcsSetReferenceForce(MP_FCS_ROB_ID rob_id, MP_FCS_AXES_DATA fref_data);
int mpFcsEndImp(MP_FCS_ROB_ID rob_id);
int mpMotStart(int options);
int mpMotStop(int options);
int mpMotTargetClear(CTRLG_T grp, int options);
int mpMotTargetSend(CTRLG_T grp, MP_TARGET *target, int timeout);
int mpMotTargetReceive(int grp_no, int id, int *recv_id, int timeout, int options);
int mpMotSetCoord(int grp_no, MP_COORD_TYPE type, int aux);
int mpMotSetTool(int grp_no, int tool_no);
int mpMotSetSpeed(int grp_no, MP_SPEED *spd);
void mpUsrRoot(int a1, int a2, int a3, int a4, int a5, int a6, int a7, int a8, int a9, int a10);

#endif
