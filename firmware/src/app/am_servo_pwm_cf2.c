/*
 * am_servo_pwm_cf2.c - the two arm servos on the Crazyflie 2.x deck pins (cf2 only).
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * Servo 1 (joint 1) on deck IO1 = PB8, TIM4 channel 3; servo 2 (joint 2) on deck MOSI = PA7,
 * TIM14 channel 1 (the firmware's servoMapIO1 / servoMapMOSI in motors_def.c). With the
 * BigQuad deck the four ESCs take TX2, IO3, IO2 and RX2 (TIM2, TIM3), so these are the two
 * timer pins left. Both timers run from the 84 MHz APB1 timer clock, prescaled to 1 MHz
 * (1 us per count) with a 20000-count period: 50 Hz frames, pulse = compare value in us.
 * Conflicts: MOSI is the deck SPI bus (no SPI deck: micro-SD, Flow, Loco) and the BigQuad's
 * CPPM input (leave CONFIG_DECK_BIGQUAD_ENABLE_CPPM off); IO1 is used by the Loco, AI and
 * load-cell decks; TIM4 also clocks the stock brushed M4 pad (PB9), unused with the BigQuad.
 */
#include "stm32fxxx.h"

#include "motors.h"

#include "am_app.h"
#include "am_servo.h"

#define AM_SERVO_TIMER_HZ 1000000u
#define AM_APB1_TIMER_HZ 84000000u

extern const MotorPerifDef *servoMapIO1;
extern const MotorPerifDef *servoMapMOSI;

static const MotorPerifDef *const *maps[AM_SERVO_COUNT] = {&servoMapIO1, &servoMapMOSI};
static bool isInit;

static void initOne(const MotorPerifDef *m) {
  GPIO_InitTypeDef gpio;
  TIM_TimeBaseInitTypeDef base;
  TIM_OCInitTypeDef oc;
  RCC_AHB1PeriphClockCmd(m->gpioPerif, ENABLE);
  RCC_APB1PeriphClockCmd(m->timPerif, ENABLE);
  GPIO_StructInit(&gpio);
  gpio.GPIO_Mode = GPIO_Mode_AF;
  gpio.GPIO_OType = GPIO_OType_PP;
  gpio.GPIO_PuPd = GPIO_PuPd_NOPULL;
  gpio.GPIO_Speed = GPIO_Speed_2MHz;
  gpio.GPIO_Pin = m->gpioPin;
  GPIO_Init(m->gpioPort, &gpio);
  GPIO_PinAFConfig(m->gpioPort, m->gpioPinSource, m->gpioAF);
  TIM_TimeBaseStructInit(&base);
  base.TIM_Period = AM_SERVO_FRAME_US - 1u;
  base.TIM_Prescaler = (uint16_t)(AM_APB1_TIMER_HZ / AM_SERVO_TIMER_HZ - 1u);
  base.TIM_ClockDivision = 0;
  base.TIM_CounterMode = TIM_CounterMode_Up;
  TIM_TimeBaseInit(m->tim, &base);
  TIM_OCStructInit(&oc);
  oc.TIM_OCMode = TIM_OCMode_PWM1;
  oc.TIM_OutputState = TIM_OutputState_Enable;
  oc.TIM_Pulse = 0;
  oc.TIM_OCPolarity = TIM_OCPolarity_High;
  oc.TIM_OCIdleState = TIM_OCIdleState_Set;
  m->ocInit(m->tim, &oc);
  m->preloadConfig(m->tim, TIM_OCPreload_Enable);
  TIM_ARRPreloadConfig(m->tim, ENABLE);
  TIM_Cmd(m->tim, ENABLE);
}

void amServoPwmInit(void) {
  if (isInit) {
    return;
  }
  for (int i = 0; i < AM_SERVO_COUNT; i++) {
    initOne(*maps[i]);
  }
  isInit = true;
}

void amServoPwmSet(int index, uint16_t pulse_us) {
  if (!isInit || index < 0 || index >= AM_SERVO_COUNT) {
    return;
  }
  const MotorPerifDef *m = *maps[index];
  m->setCompare(m->tim, pulse_us);
}
